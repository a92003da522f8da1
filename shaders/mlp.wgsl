// The mlp model's eval forward on the newest observation of the window (template: see
// gru.wgsl): no recurrent state, so the steps are empty and the head does everything.
fn eval_steps_WGT(i: u32, xi: u32, t0: u32, t1: u32) {}
fn eval_begin_WGT(i: u32, t0: u32) {}
fn eval_step_WGT() {}
fn eval_end_WGT(i: u32, t1: u32) {}

fn eval_head_WGT(i: u32, xi: u32) -> array<f32, A> {
    let xb = (xi * N + N - 1u) * D;
    var a: array<f32, F>;
    for (var k = 0u; k < F; k++) {
        var acc = 0.0;
        for (var j = 0u; j < D; j++) { acc += WGT(DW0 + k * D + j) * win[xb + j]; }
        a[k] = max(WGT(DB0 + k) + acc, 0.0);
    }
    // fc2, ReLU and fc3 one fc2 unit at a time
    var q: array<f32, A>;
    for (var k = 0u; k < F; k++) {
        var acc = 0.0;
        for (var j = 0u; j < F; j++) { acc += WGT(DW1 + k * F + j) * a[j]; }
        let a2 = max(WGT(DB1 + k) + acc, 0.0);
        for (var m = 0u; m < A; m++) { q[m] += WGT(DW2 + m * F + k) * a2; }
    }
    for (var m = 0u; m < A; m++) { q[m] = WGT(DB2 + m) + q[m]; }
    return q;
}
