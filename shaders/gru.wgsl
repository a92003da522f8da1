// The gru model's eval forward (no dropout), one invocation per sample, time-major: all layers
// inside one loop over the window, the hidden state in a small private array.
// A template (gpu::shader::Module::instance): composed once per weight buffer with every `WGT`
// replaced by the accessor (WM = main net, WT = target net), so this defines qnet_WM / qnet_WT.
// Input: window i at win[i * N * D], [N, D] row-major. Output: Q [A].

fn qnet_WGT(i: u32) -> array<f32, A> {
    var h: array<f32, LH>;   // hidden state of every layer, zero before the window
    var hn: array<f32, H>;   // the new state of the current layer
    var x: array<f32, XMAX>; // the current layer's input
    let xb = i * N * D;
    for (var t = 0u; t < N; t++) {
        for (var j = 0u; j < D; j++) { x[j] = win[xb + t * D + j]; }
        for (var l = 0u; l < L; l++) {
            let inp = in_size(l);
            let wih = off_wih(l);
            let whh = off_whh(l);
            let bih = off_bih(l);
            let bhh = off_bhh(l);
            for (var u = 0u; u < H; u++) {
                var xr = 0.0; var xz = 0.0; var xn = 0.0;
                for (var j = 0u; j < inp; j++) {
                    let xj = x[j];
                    xr += WGT(wih + u * inp + j) * xj;
                    xz += WGT(wih + (H + u) * inp + j) * xj;
                    xn += WGT(wih + (2u * H + u) * inp + j) * xj;
                }
                var hr = 0.0; var hz = 0.0; var hh = 0.0;
                for (var j = 0u; j < H; j++) {
                    let hj = h[l * H + j];
                    hr += WGT(whh + u * H + j) * hj;
                    hz += WGT(whh + (H + u) * H + j) * hj;
                    hh += WGT(whh + (2u * H + u) * H + j) * hj;
                }
                let r = sigmoid(WGT(bih + u) + xr + WGT(bhh + u) + hr);
                let z = sigmoid(WGT(bih + H + u) + xz + WGT(bhh + H + u) + hz);
                let nn = tanh_f(WGT(bih + 2u * H + u) + xn + r * (WGT(bhh + 2u * H + u) + hh));
                hn[u] = (1.0 - z) * nn + z * h[l * H + u];
            }
            for (var u = 0u; u < H; u++) {
                h[l * H + u] = hn[u];
                x[u] = hn[u];
            }
        }
    }
    // head: fc1, ReLU, fc2, one fc1 unit at a time (no private array of the F activations)
    var q: array<f32, A>;
    for (var k = 0u; k < F; k++) {
        var acc = 0.0;
        for (var j = 0u; j < H; j++) { acc += WGT(DW0 + k * H + j) * x[j]; }
        let a = max(WGT(DB0 + k) + acc, 0.0);
        for (var m = 0u; m < A; m++) { q[m] += WGT(DW1 + m * F + k) * a; }
    }
    for (var m = 0u; m < A; m++) { q[m] = WGT(DB1 + m) + q[m]; }
    return q;
}
