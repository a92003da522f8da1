// The gru model's eval forward (no dropout), one invocation per sample, time-major: steps
// t0 .. t1 - 1 of the window, all layers inside each step. The recurrent state lives in private
// arrays and, between the dispatches of a split forward, in the kernel's eval state buffer (hs /
// hs_set, nn_state.wgsl): lavapipe ends every loop of an invocation after 65535 iterations in
// all, and a long window of a wide net takes more (src/gpu/nn.rs, `UpdatePlan`). The dot
// products take 8 weights at a time (w8, nn_fetch_*.wgsl), the rest one by one; every
// invocation runs every loop (no early return: the subgroup fetch needs all lanes).
// A template (gpu::shader::Module::instance): composed once per weight buffer with every `WGT`
// replaced by the accessor (WM = main net, WT = target net), so this defines eval_steps_WM /
// eval_head_WM and eval_steps_WT / eval_head_WT. Input: window xi at win[xi * N * D], [N, D].

// The recurrent state of every layer [LH] during a dispatch, in registers (private memory): a
// storage access costs lavapipe about ten times a private one. It goes through the eval state
// buffer only between the dispatches of a split forward.
var<private> h_WGT: array<f32, LH>;
// one layer's new state, written back after all its units (they read the old one)
var<private> hn_WGT: array<f32, H>;

// Input j of layer l at the current step: the window's (ev_x0, nn_state.wgsl) for layer 0, else
// layer l - 1's new state.
fn eval_x_WGT(l: u32, j: u32) -> f32 {
    if (l == 0u) { return ev_x0[j]; }
    return h_WGT[(l - 1u) * H + j];
}

// Unit u of layer l from its gates' input sums (W_ih x) (ar, az, an) and (W_hh h) (hr, hz, hh)
// and its biases bi = b_ih (r, z, n), bh = b_hh (r, z, n): the new state into hn. Called once
// per unit of a block with constant indices into the block's sums (an index that varies at run
// time costs lavapipe a select over all 8), and for each unit past the last block.
fn eval_unit_WGT(l: u32, u: u32, ar: f32, az: f32, an: f32, hr: f32, hz: f32, hh: f32, bi: vec3<f32>, bh: vec3<f32>) {
    let r = sigmoid(bi.x + ar + bh.x + hr);
    let z = sigmoid(bi.y + az + bh.y + hz);
    let nn = tanh_f(bi.z + an + r * (bh.z + hh));
    hn_WGT[u] = (1.0 - z) * nn + z * h_WGT[l * H + u];
}

// Steps t0 .. t1 - 1 of state slot i on window xi: eval_begin, then per step the window's
// input (eval_read_x0) and eval_step, then eval_end. The TD target runs the steps of both nets
// this way, side by side, so that each step's input is read once for both (td_target.wgsl).
fn eval_steps_WGT(i: u32, xi: u32, t0: u32, t1: u32) {
    eval_begin_WGT(i, t0);
    for (var t = t0; t < t1; t++) {
        eval_read_x0(xi, t);
        eval_step_WGT();
    }
    eval_end_WGT(i, t1);
}

// The state of slot i before step t0: zero before the window, else what the previous dispatch
// left.
fn eval_begin_WGT(i: u32, t0: u32) {
    if (t0 == 0u) {
        for (var k = 0u; k < LH; k++) { h_WGT[k] = 0.0; }
    } else {
        for (var k = 0u; k < LH; k++) { h_WGT[k] = hs(NET_WGT, i, k); }
    }
}

// One step of every layer, layer 0 on ev_x0.
fn eval_step_WGT() {
    for (var l = 0u; l < L; l++) {
        let inp = in_size(l);
        let wih = off_wih(l);
        let whh = off_whh(l);
        let bih = off_bih(l);
        let bhh = off_bhh(l);
        let hb = l * H;
        // 8 units at a time: one read of each input and state value per block of 8
        for (var u0 = 0u; u0 + 8u <= H; u0 += 8u) {
            var ar = array<f32, 8>(); var az = array<f32, 8>(); var an = array<f32, 8>();
            let ri = wih + u0 * inp;
            for (var j = 0u; j < inp; j++) {
                let x = eval_x_WGT(l, j);
                ar = axpy8(ar, w8_WGT(ri + j, inp), x);
                az = axpy8(az, w8_WGT(ri + H * inp + j, inp), x);
                an = axpy8(an, w8_WGT(ri + 2u * H * inp + j, inp), x);
            }
            var hr = array<f32, 8>(); var hz = array<f32, 8>(); var hh = array<f32, 8>();
            let rh = whh + u0 * H;
            for (var j = 0u; j < H; j++) {
                let h = h_WGT[hb + j];
                hr = axpy8(hr, w8_WGT(rh + j, H), h);
                hz = axpy8(hz, w8_WGT(rh + H * H + j, H), h);
                hh = axpy8(hh, w8_WGT(rh + 2u * H * H + j, H), h);
            }
            // the block's biases b_ih (bi*) and b_hh (bh*), 8 at a time (a scalar load of a
            // weight is a gather on lavapipe: TD target 57 against 53 ms with one thread)
            let bir = w8_WGT(bih + u0, 1u); let biz = w8_WGT(bih + H + u0, 1u); let bin = w8_WGT(bih + 2u * H + u0, 1u);
            let bhr = w8_WGT(bhh + u0, 1u); let bhz = w8_WGT(bhh + H + u0, 1u); let bhn = w8_WGT(bhh + 2u * H + u0, 1u);
            eval_unit_WGT(l, u0, ar[0], az[0], an[0], hr[0], hz[0], hh[0], vec3<f32>(bir[0], biz[0], bin[0]), vec3<f32>(bhr[0], bhz[0], bhn[0]));
            eval_unit_WGT(l, u0 + 1u, ar[1], az[1], an[1], hr[1], hz[1], hh[1], vec3<f32>(bir[1], biz[1], bin[1]), vec3<f32>(bhr[1], bhz[1], bhn[1]));
            eval_unit_WGT(l, u0 + 2u, ar[2], az[2], an[2], hr[2], hz[2], hh[2], vec3<f32>(bir[2], biz[2], bin[2]), vec3<f32>(bhr[2], bhz[2], bhn[2]));
            eval_unit_WGT(l, u0 + 3u, ar[3], az[3], an[3], hr[3], hz[3], hh[3], vec3<f32>(bir[3], biz[3], bin[3]), vec3<f32>(bhr[3], bhz[3], bhn[3]));
            eval_unit_WGT(l, u0 + 4u, ar[4], az[4], an[4], hr[4], hz[4], hh[4], vec3<f32>(bir[4], biz[4], bin[4]), vec3<f32>(bhr[4], bhz[4], bhn[4]));
            eval_unit_WGT(l, u0 + 5u, ar[5], az[5], an[5], hr[5], hz[5], hh[5], vec3<f32>(bir[5], biz[5], bin[5]), vec3<f32>(bhr[5], bhz[5], bhn[5]));
            eval_unit_WGT(l, u0 + 6u, ar[6], az[6], an[6], hr[6], hz[6], hh[6], vec3<f32>(bir[6], biz[6], bin[6]), vec3<f32>(bhr[6], bhz[6], bhn[6]));
            eval_unit_WGT(l, u0 + 7u, ar[7], az[7], an[7], hr[7], hz[7], hh[7], vec3<f32>(bir[7], biz[7], bin[7]), vec3<f32>(bhr[7], bhz[7], bhn[7]));
        }
        // the units past the last block of 8, one at a time
        for (var u = H / 8u * 8u; u < H; u++) {
            let ri = wih + u * inp;
            let zi = ri + H * inp;
            let ni = zi + H * inp;
            var ax = vec3<f32>(0.0);
            for (var j = 0u; j < inp; j++) {
                ax += vec3<f32>(WGT(ri + j), WGT(zi + j), WGT(ni + j)) * eval_x_WGT(l, j);
            }
            let rh = whh + u * H;
            let zh = rh + H * H;
            let nh = zh + H * H;
            var ah = vec3<f32>(0.0);
            for (var j = 0u; j < H; j++) {
                ah += vec3<f32>(WGT(rh + j), WGT(zh + j), WGT(nh + j)) * h_WGT[hb + j];
            }
            let bi = vec3<f32>(WGT(bih + u), WGT(bih + H + u), WGT(bih + 2u * H + u));
            let bh = vec3<f32>(WGT(bhh + u), WGT(bhh + H + u), WGT(bhh + 2u * H + u));
            eval_unit_WGT(l, u, ax.x, ax.y, ax.z, ah.x, ah.y, ah.z, bi, bh);
        }
        for (var u = 0u; u < H; u++) { h_WGT[hb + u] = hn_WGT[u]; }
    }
}

// The next dispatch of a split forward goes on from the state after step t1 - 1.
fn eval_end_WGT(i: u32, t1: u32) {
    if (t1 < N) {
        for (var k = 0u; k < LH; k++) { hs_set(NET_WGT, i, k, h_WGT[k]); }
    }
}

// Q [A] from the last layer's state after the last step: fc1, ReLU, fc2, one fc1 unit at a time.
fn eval_head_WGT(i: u32, xi: u32) -> array<f32, A> {
    let hb = (L - 1u) * H;
    var q: array<f32, A>;
    for (var k = 0u; k < F; k++) {
        let row = DW0 + k * H;
        var acc = 0.0;
        var j = 0u;
        for (; j + 8u <= H; j += 8u) {
            let h = array<f32, 8>(
                h_WGT[hb + j], h_WGT[hb + j + 1u], h_WGT[hb + j + 2u], h_WGT[hb + j + 3u],
                h_WGT[hb + j + 4u], h_WGT[hb + j + 5u], h_WGT[hb + j + 6u], h_WGT[hb + j + 7u],
            );
            acc += dot8(w8_WGT(row + j, 1u), h);
        }
        for (; j < H; j++) { acc += WGT(row + j) * h_WGT[hb + j]; }
        let a = max(WGT(DB0 + k) + acc, 0.0);
        for (var m = 0u; m < A; m++) { q[m] += WGT(DW1 + m * F + k) * a; }
    }
    for (var m = 0u; m < A; m++) { q[m] = WGT(DB1 + m) + q[m]; }
    return q;
}
