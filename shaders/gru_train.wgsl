// The gru model in train mode, one invocation per sample, on its tape (field k at
// rec[ri(bl, k)], layout in nn_common.wgsl). The forward records what the backward needs; the
// state between steps lives in the tape itself (step t's new state is the h_prev of step t + 1
// and, with dropout applied, the x of layer l + 1), so the steps can be split over several
// dispatches (see gru.wgsl). The backward (BPTT over the window) turns the recorded gates into
// deltas in place, carrying dL/dh and dL/dx in the tape's carry fields. The gradient itself is
// summed from the tapes by grad_partial.wgsl. Dropout: on the inputs of layers l >= 1 and
// after the ReLU.

// Forward steps t0 .. t1 - 1 of local sample bl (global index bg). The dot products take 8
// weights at a time (w8_WM, nn_fetch_*.wgsl).
fn train_steps(bl: u32, bg: u32, t0: u32, t1: u32) {
    for (var t = t0; t < t1; t++) {
        for (var l = 0u; l < L; l++) {
            let blk = block(l, t);
            let inp = in_size(l);
            let hp = blk + inp;
            let g = hp + H;
            if (l == 0u) {
                for (var j = 0u; j < D; j++) { rec[ri(bl, blk + j)] = win[(bg * N + t) * D + j]; }
            }
            if (t == 0u) {
                for (var j = 0u; j < H; j++) { rec[ri(bl, hp + j)] = 0.0; }
            }
            let wih = off_wih(l);
            let whh = off_whh(l);
            let bih = off_bih(l);
            let bhh = off_bhh(l);
            for (var u = 0u; u < H; u++) {
                let ri_ = wih + u * inp;
                let zi = ri_ + H * inp;
                let ni = zi + H * inp;
                var ax = vec3<f32>(0.0);
                var j = 0u;
                for (; j + 8u <= inp; j += 8u) {
                    let x = tape8(bl, blk + j);
                    ax += vec3<f32>(dot8(w8_WM(ri_ + j, 1u), x), dot8(w8_WM(zi + j, 1u), x), dot8(w8_WM(ni + j, 1u), x));
                }
                for (; j < inp; j++) {
                    ax += vec3<f32>(WM(ri_ + j), WM(zi + j), WM(ni + j)) * rec[ri(bl, blk + j)];
                }
                let rh = whh + u * H;
                let zh = rh + H * H;
                let nh = zh + H * H;
                var ah = vec3<f32>(0.0);
                j = 0u;
                for (; j + 8u <= H; j += 8u) {
                    let h = tape8(bl, hp + j);
                    ah += vec3<f32>(dot8(w8_WM(rh + j, 1u), h), dot8(w8_WM(zh + j, 1u), h), dot8(w8_WM(nh + j, 1u), h));
                }
                for (; j < H; j++) {
                    ah += vec3<f32>(WM(rh + j), WM(zh + j), WM(nh + j)) * rec[ri(bl, hp + j)];
                }
                let r = sigmoid(WM(bih + u) + ax.x + WM(bhh + u) + ah.x);
                let z = sigmoid(WM(bih + H + u) + ax.y + WM(bhh + H + u) + ah.y);
                let hnv = WM(bhh + 2u * H + u) + ah.z;
                let nn = tanh_f(WM(bih + 2u * H + u) + ax.z + r * hnv);
                rec[ri(bl, g + u)] = r;
                rec[ri(bl, g + H + u)] = z;
                rec[ri(bl, g + 2u * H + u)] = nn;
                rec[ri(bl, g + 3u * H + u)] = hnv;
                let hn = (1.0 - z) * nn + z * rec[ri(bl, hp + u)];
                if (t + 1u < N) { rec[ri(bl, block(l, t + 1u) + inp + u)] = hn; }
                if (l + 1u < L) {
                    let m = drop_mask(up.seed, up.iteration, bg, (l * N + t) * H + u);
                    rec[ri(bl, block(l + 1u, t) + u)] = hn * m;
                } else if (t + 1u == N) {
                    rec[ri(bl, IN0 + u)] = hn;
                }
            }
        }
    }
}

// The head after the last step: Q ends up in tape fields DQ ...
fn train_head(bl: u32, bg: u32) {
    dense_fwd(bl, DW0, DB0, H, F, IN0, DL0);
    relu_drop(bl, DL0, IN1, F, bg, (L - 1u) * N * H);
    dense_fwd(bl, DW1, DB1, F, A, IN1, DL1);
}

// Backward of the head given dL/dQ in tape fields DQ ...: the head's deltas, then the carry
// for the backward steps (dL/dh of the last layer, zeros for the others and for dL/dx).
fn head_backward(bl: u32, bg: u32) {
    dense_relu_back(bl, DW1, F, A, DL1, IN1, DL0);
    for (var k = 0u; k < LH + H; k++) { rec[ri(bl, CARRY + k)] = 0.0; }
    let dh = CARRY + (L - 1u) * H;
    for (var j = 0u; j < H; j++) {
        rec[ri(bl, dh + j)] = dense_col(bl, DW0 + j, H, F, DL0);
    }
}

// Backward steps t1 - 1 down to t0 of local sample bl.
fn backward_steps(bl: u32, bg: u32, t0: u32, t1: u32) {
    let dx = CARRY + LH;
    for (var tt = t0; tt < t1; tt++) {
        let t = t0 + t1 - 1u - tt;
        for (var ll = 0u; ll < L; ll++) {
            let l = L - 1u - ll;
            let blk = block(l, t);
            let inp = in_size(l);
            let hp = blk + inp;
            let g = hp + H;
            let dh = CARRY + l * H;
            if (l + 1u < L) {
                for (var j = 0u; j < H; j++) {
                    let m = drop_mask(up.seed, up.iteration, bg, (l * N + t) * H + j);
                    rec[ri(bl, dh + j)] = rec[ri(bl, dh + j)] + rec[ri(bl, dx + j)] * m;
                }
            }
            for (var u = 0u; u < H; u++) {
                let r = rec[ri(bl, g + u)];
                let z = rec[ri(bl, g + H + u)];
                let nn = rec[ri(bl, g + 2u * H + u)];
                let hn = rec[ri(bl, g + 3u * H + u)];
                let d = rec[ri(bl, dh + u)];
                let dnn = d * (1.0 - z);
                let dz = d * (rec[ri(bl, hp + u)] - nn);
                let dan = dnn * (1.0 - nn * nn);
                let dr = dan * hn;
                rec[ri(bl, g + u)] = dr * r * (1.0 - r);
                rec[ri(bl, g + H + u)] = dz * z * (1.0 - z);
                rec[ri(bl, g + 2u * H + u)] = dan;
                rec[ri(bl, g + 3u * H + u)] = dan * r;
                // dL/dh_prev through the state path; the gates' part is added below
                rec[ri(bl, dh + u)] = d * z;
            }
            // dL/dh_prev += W_hh^T (d_r, d_z, d_hn); d_hn sits H further on than the gate index
            let whh = off_whh(l);
            for (var j = 0u; j < H; j++) {
                var acc = 0.0;
                var k = 0u;
                for (; k + 8u <= 3u * H; k += 8u) {
                    let d = array<f32, 8>(
                        rec[ri(bl, g + k + select(0u, H, k >= 2u * H))], rec[ri(bl, g + k + 1u + select(0u, H, k + 1u >= 2u * H))],
                        rec[ri(bl, g + k + 2u + select(0u, H, k + 2u >= 2u * H))], rec[ri(bl, g + k + 3u + select(0u, H, k + 3u >= 2u * H))],
                        rec[ri(bl, g + k + 4u + select(0u, H, k + 4u >= 2u * H))], rec[ri(bl, g + k + 5u + select(0u, H, k + 5u >= 2u * H))],
                        rec[ri(bl, g + k + 6u + select(0u, H, k + 6u >= 2u * H))], rec[ri(bl, g + k + 7u + select(0u, H, k + 7u >= 2u * H))],
                    );
                    acc += dot8(w8_WM(whh + k * H + j, H), d);
                }
                for (; k < 3u * H; k++) {
                    acc += WM(whh + k * H + j) * rec[ri(bl, g + k + select(0u, H, k >= 2u * H))];
                }
                rec[ri(bl, dh + j)] = rec[ri(bl, dh + j)] + acc;
            }
            // dL/dx = W_ih^T (d_r, d_z, d_n), for the layer below
            if (l > 0u) {
                let wih = off_wih(l);
                for (var j = 0u; j < H; j++) {
                    var acc = 0.0;
                    var k = 0u;
                    for (; k + 8u <= 3u * H; k += 8u) {
                        acc += dot8(w8_WM(wih + k * H + j, H), tape8(bl, g + k));
                    }
                    for (; k < 3u * H; k++) { acc += WM(wih + k * H + j) * rec[ri(bl, g + k)]; }
                    rec[ri(bl, dx + j)] = acc;
                }
            }
        }
    }
}
