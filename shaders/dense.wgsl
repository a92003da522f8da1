// Dense layers of the Q-network head on the per-sample tape `rec` (train mode), forward and
// backward side by side. W is [nout, nin] row-major at `w`, bias at `b`; `rb` is the sample's
// index in the tile and the other offsets are tape fields (rec[ri(rb, field)]).

// Tape fields k .. k + 7 of local sample b.
fn tape8(b: u32, k: u32) -> array<f32, 8> {
    return array<f32, 8>(
        rec[ri(b, k)], rec[ri(b, k + 1u)], rec[ri(b, k + 2u)], rec[ri(b, k + 3u)],
        rec[ri(b, k + 4u)], rec[ri(b, k + 5u)], rec[ri(b, k + 6u)], rec[ri(b, k + 7u)],
    );
}

// sum_{j < n} W[a + j s] rec[x + j]: 8 weights at a time (w8_WM, nn_fetch_*.wgsl), then one by one
fn dense_col(rb: u32, a: u32, s: u32, n: u32, x: u32) -> f32 {
    var acc = 0.0;
    var j = 0u;
    for (; j + 8u <= n; j += 8u) { acc += dot8(w8_WM(a + j * s, s), tape8(rb, x + j)); }
    for (; j < n; j++) { acc += WM(a + j * s) * rec[ri(rb, x + j)]; }
    return acc;
}

// rec[yout + i] = b[i] + sum_j W[i, j] rec[xin + j]   (the pre-activation)
fn dense_fwd(rb: u32, w: u32, b: u32, nin: u32, nout: u32, xin: u32, yout: u32) {
    for (var i = 0u; i < nout; i++) {
        rec[ri(rb, yout + i)] = WM(b + i) + dense_col(rb, w + i * nin, 1u, nin, xin);
    }
}

// rec[out + j] = relu(rec[pre + j]) * mask(site0 + j)   (the next layer's input)
fn relu_drop(rb: u32, pre: u32, out: u32, n: u32, sample: u32, site0: u32) {
    for (var j = 0u; j < n; j++) {
        let m = drop_mask(up.seed, up.iteration, sample, site0 + j);
        rec[ri(rb, out + j)] = max(rec[ri(rb, pre + j)], 0.0) * m;
    }
}

// Backward of `dense_fwd` followed by `relu_drop`: given the deltas dL/dpre at `dl_out`
// [nout], write dL/dpre of the previous layer at `dl_in` [nin] (overwriting its pre-activation):
// (W^T delta)_j * mask_j where the kept ReLU output `a_in` is positive, else 0. (The input a is
// relu(pre) * mask, so a > 0 exactly where both the ReLU and the mask let the gradient through.)
fn dense_relu_back(rb: u32, w: u32, nin: u32, nout: u32, dl_out: u32, a_in: u32, dl_in: u32) {
    for (var j = 0u; j < nin; j++) {
        let acc = dense_col(rb, w + j, nin, nout, dl_out);
        rec[ri(rb, dl_in + j)] = select(0.0, acc * INV_KEEP, rec[ri(rb, a_in + j)] > 0.0);
    }
}
