// The gru model in train mode, one invocation per sample: the forward records what backward
// needs in the sample's tape (field k at rec[ri(bl, k)], layout in nn_common.wgsl), the backward
// (BPTT over the window) turns the recorded gates into deltas in place. The gradient itself is
// summed from the tapes by grad_partial.wgsl. Dropout: on the inputs of layers l >= 1 and after ReLU.

// Forward of local sample bl (global index bg): Q ends up in record fields DQ ...
fn train_forward(bl: u32, bg: u32) {
    let rb = bl;
    var h: array<f32, LH>;
    var x: array<f32, XMAX>; // this layer's input (also recorded)
    var hp: array<f32, H>;   // this layer's previous state (also recorded)
    let xb = bg * N * D;
    for (var t = 0u; t < N; t++) {
        for (var l = 0u; l < L; l++) {
            let blk = block(l, t);
            let inp = in_size(l);
            if (l == 0u) {
                for (var j = 0u; j < D; j++) { x[j] = win[xb + t * D + j]; }
            } else {
                for (var j = 0u; j < H; j++) {
                    let m = drop_mask(up.seed, up.iteration, bg, ((l - 1u) * N + t) * H + j);
                    x[j] = h[(l - 1u) * H + j] * m;
                }
            }
            for (var j = 0u; j < inp; j++) { rec[ri(rb, blk + j)] = x[j]; }
            for (var j = 0u; j < H; j++) {
                hp[j] = h[l * H + j];
                rec[ri(rb, blk + inp + j)] = hp[j];
            }
            let wih = off_wih(l);
            let whh = off_whh(l);
            let bih = off_bih(l);
            let bhh = off_bhh(l);
            let g = blk + inp + H;
            for (var u = 0u; u < H; u++) {
                var xr = 0.0; var xz = 0.0; var xn = 0.0;
                for (var j = 0u; j < inp; j++) {
                    let xj = x[j];
                    xr += WM(wih + u * inp + j) * xj;
                    xz += WM(wih + (H + u) * inp + j) * xj;
                    xn += WM(wih + (2u * H + u) * inp + j) * xj;
                }
                var hr = 0.0; var hz = 0.0; var hh = 0.0;
                for (var j = 0u; j < H; j++) {
                    let hj = hp[j];
                    hr += WM(whh + u * H + j) * hj;
                    hz += WM(whh + (H + u) * H + j) * hj;
                    hh += WM(whh + (2u * H + u) * H + j) * hj;
                }
                let r = sigmoid(WM(bih + u) + xr + WM(bhh + u) + hr);
                let z = sigmoid(WM(bih + H + u) + xz + WM(bhh + H + u) + hz);
                let hnv = WM(bhh + 2u * H + u) + hh;
                let nn = tanh_f(WM(bih + 2u * H + u) + xn + r * hnv);
                rec[ri(rb, g + u)] = r;
                rec[ri(rb, g + H + u)] = z;
                rec[ri(rb, g + 2u * H + u)] = nn;
                rec[ri(rb, g + 3u * H + u)] = hnv;
                h[l * H + u] = (1.0 - z) * nn + z * hp[u];
            }
        }
    }
    for (var j = 0u; j < H; j++) { rec[ri(rb, IN0 + j)] = h[(L - 1u) * H + j]; }
    dense_fwd(rb, DW0, DB0, H, F, IN0, DL0);
    relu_drop(rb, DL0, IN1, F, bg, (L - 1u) * N * H);
    dense_fwd(rb, DW1, DB1, F, A, IN1, DL1);
}

// Backward of local sample bl, given dL/dQ in record fields DQ ...
fn train_backward(bl: u32, bg: u32) {
    let rb = bl;
    var dh: array<f32, LH>;   // dL/dh(l): from step t + 1, then the total at step t
    var dx: array<f32, H>;    // dL/d(input of layer l + 1) at step t
    var dhp: array<f32, H>;
    var dg: array<f32, H4>;   // this step's deltas d_r d_z d_n d_hn (also recorded)
    dense_relu_back(rb, DW1, F, A, DL1, IN1, DL0);
    for (var j = 0u; j < H; j++) {
        var acc = 0.0;
        for (var i = 0u; i < F; i++) { acc += WM(DW0 + i * H + j) * rec[ri(rb, DL0 + i)]; }
        dh[(L - 1u) * H + j] = acc;
    }
    for (var tt = 0u; tt < N; tt++) {
        let t = N - 1u - tt;
        for (var ll = 0u; ll < L; ll++) {
            let l = L - 1u - ll;
            let blk = block(l, t);
            let inp = in_size(l);
            let g = blk + inp + H;
            if (l + 1u < L) {
                for (var j = 0u; j < H; j++) {
                    dh[l * H + j] += dx[j] * drop_mask(up.seed, up.iteration, bg, (l * N + t) * H + j);
                }
            }
            for (var u = 0u; u < H; u++) {
                let r = rec[ri(rb, g + u)];
                let z = rec[ri(rb, g + H + u)];
                let nn = rec[ri(rb, g + 2u * H + u)];
                let hn = rec[ri(rb, g + 3u * H + u)];
                let d = dh[l * H + u];
                let dnn = d * (1.0 - z);
                let dz = d * (rec[ri(rb, blk + inp + u)] - nn);
                dhp[u] = d * z;
                let dan = dnn * (1.0 - nn * nn);
                let dr = dan * hn;
                dg[u] = dr * r * (1.0 - r);
                dg[H + u] = dz * z * (1.0 - z);
                dg[2u * H + u] = dan;
                dg[3u * H + u] = dan * r;
            }
            for (var k = 0u; k < 4u * H; k++) { rec[ri(rb, g + k)] = dg[k]; }
            let whh = off_whh(l);
            for (var j = 0u; j < H; j++) {
                var acc = 0.0;
                for (var k = 0u; k < 3u * H; k++) {
                    acc += WM(whh + k * H + j) * dg[k + select(0u, H, k >= 2u * H)];
                }
                dh[l * H + j] = dhp[j] + acc;
            }
            if (l > 0u) {
                let wih = off_wih(l);
                for (var j = 0u; j < H; j++) {
                    var acc = 0.0;
                    for (var k = 0u; k < 3u * H; k++) { acc += WM(wih + k * H + j) * dg[k]; }
                    dx[j] = acc;
                }
            }
        }
    }
}
