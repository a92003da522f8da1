// The gru model's eval forward (no dropout), one invocation per sample, time-major: steps
// t0 .. t1 - 1 of the window, all layers inside each step. The recurrent state lives in the
// kernel's eval state buffer (hs / hs_set, declared by the kernel file), in two halves by the
// parity of the step (step t writes half t & 1 and reads the other), so a forward can be split
// over several dispatches: lavapipe ends every loop of an invocation after 65535 iterations in
// all, and a long window of a wide net takes more (src/gpu/nn.rs, `UpdatePlan`). The dot
// products go 4 weights at a time for the same reason.
// A template (gpu::shader::Module::instance): composed once per weight buffer with every `WGT`
// replaced by the accessor (WM = main net, WT = target net), so this defines eval_steps_WM /
// eval_head_WM and eval_steps_WT / eval_head_WT. Input: window xi at win[xi * N * D], [N, D].

// Input j of layer l at step t: the window for layer 0, else layer l - 1's new state.
fn eval_x_WGT(i: u32, xi: u32, l: u32, t: u32, p: u32, j: u32) -> f32 {
    if (l == 0u) { return win[(xi * N + t) * D + j]; }
    return hs(NET_WGT, i, p, (l - 1u) * H + j);
}

// Steps t0 .. t1 - 1 of state slot i on window xi.
fn eval_steps_WGT(i: u32, xi: u32, t0: u32, t1: u32) {
    if (t0 == 0u) {
        // the state before the window (read by step 0 from half 1)
        for (var k = 0u; k < LH; k++) { hs_set(NET_WGT, i, 1u, k, 0.0); }
    }
    for (var t = t0; t < t1; t++) {
        let p = t & 1u;
        let q = 1u - p;
        for (var l = 0u; l < L; l++) {
            let inp = in_size(l);
            let wih = off_wih(l);
            let whh = off_whh(l);
            let bih = off_bih(l);
            let bhh = off_bhh(l);
            for (var u = 0u; u < H; u++) {
                // (r, z, n) rows of W_ih x and of W_hh h
                let ri = wih + u * inp;
                let zi = ri + H * inp;
                let ni = zi + H * inp;
                var ax = vec3<f32>(0.0);
                var j = 0u;
                for (; j + 4u <= inp; j += 4u) {
                    let x0 = eval_x_WGT(i, xi, l, t, p, j);
                    let x1 = eval_x_WGT(i, xi, l, t, p, j + 1u);
                    let x2 = eval_x_WGT(i, xi, l, t, p, j + 2u);
                    let x3 = eval_x_WGT(i, xi, l, t, p, j + 3u);
                    ax += vec3<f32>(WGT(ri + j), WGT(zi + j), WGT(ni + j)) * x0
                        + vec3<f32>(WGT(ri + j + 1u), WGT(zi + j + 1u), WGT(ni + j + 1u)) * x1
                        + vec3<f32>(WGT(ri + j + 2u), WGT(zi + j + 2u), WGT(ni + j + 2u)) * x2
                        + vec3<f32>(WGT(ri + j + 3u), WGT(zi + j + 3u), WGT(ni + j + 3u)) * x3;
                }
                for (; j < inp; j++) {
                    ax += vec3<f32>(WGT(ri + j), WGT(zi + j), WGT(ni + j)) * eval_x_WGT(i, xi, l, t, p, j);
                }
                let rh = whh + u * H;
                let zh = rh + H * H;
                let nh = zh + H * H;
                let hb = l * H;
                var ah = vec3<f32>(0.0);
                j = 0u;
                for (; j + 4u <= H; j += 4u) {
                    let h0 = hs(NET_WGT, i, q, hb + j);
                    let h1 = hs(NET_WGT, i, q, hb + j + 1u);
                    let h2 = hs(NET_WGT, i, q, hb + j + 2u);
                    let h3 = hs(NET_WGT, i, q, hb + j + 3u);
                    ah += vec3<f32>(WGT(rh + j), WGT(zh + j), WGT(nh + j)) * h0
                        + vec3<f32>(WGT(rh + j + 1u), WGT(zh + j + 1u), WGT(nh + j + 1u)) * h1
                        + vec3<f32>(WGT(rh + j + 2u), WGT(zh + j + 2u), WGT(nh + j + 2u)) * h2
                        + vec3<f32>(WGT(rh + j + 3u), WGT(zh + j + 3u), WGT(nh + j + 3u)) * h3;
                }
                for (; j < H; j++) {
                    ah += vec3<f32>(WGT(rh + j), WGT(zh + j), WGT(nh + j)) * hs(NET_WGT, i, q, hb + j);
                }
                let r = sigmoid(WGT(bih + u) + ax.x + WGT(bhh + u) + ah.x);
                let z = sigmoid(WGT(bih + H + u) + ax.y + WGT(bhh + H + u) + ah.y);
                let nn = tanh_f(WGT(bih + 2u * H + u) + ax.z + r * (WGT(bhh + 2u * H + u) + ah.z));
                hs_set(NET_WGT, i, p, hb + u, (1.0 - z) * nn + z * hs(NET_WGT, i, q, hb + u));
            }
        }
    }
}

// Q [A] from the last layer's state after the last step: fc1, ReLU, fc2, one fc1 unit at a time.
fn eval_head_WGT(i: u32, xi: u32) -> array<f32, A> {
    let p = (N - 1u) & 1u;
    let hb = (L - 1u) * H;
    var q: array<f32, A>;
    for (var k = 0u; k < F; k++) {
        let row = DW0 + k * H;
        var acc = 0.0;
        var j = 0u;
        for (; j + 4u <= H; j += 4u) {
            acc += WGT(row + j) * hs(NET_WGT, i, p, hb + j) + WGT(row + j + 1u) * hs(NET_WGT, i, p, hb + j + 1u)
                + WGT(row + j + 2u) * hs(NET_WGT, i, p, hb + j + 2u) + WGT(row + j + 3u) * hs(NET_WGT, i, p, hb + j + 3u);
        }
        for (; j < H; j++) { acc += WGT(row + j) * hs(NET_WGT, i, p, hb + j); }
        let a = max(WGT(DB0 + k) + acc, 0.0);
        for (var m = 0u; m < A; m++) { q[m] += WGT(DW1 + m * F + k) * a; }
    }
    for (var m = 0u; m < A; m++) { q[m] = WGT(DB1 + m) + q[m]; }
    return q;
}
