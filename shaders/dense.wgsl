// Dense layers of the Q-network head on the per-sample tape `rec` (train mode), forward and
// backward side by side. W is [nout, nin] row-major at `w`, bias at `b`; `rb` is the sample's
// index in the tile and the other offsets are tape fields (read with hd(field)).

// The head's tape fields [HEAD0, HEAD0 + HEAD_LEN) (every dense layer's input and
// pre-activation or delta, Q and dL/dQ last) mirrored in private memory, where the head reads
// them (a storage load costs lavapipe about ten times a private one); the tape gets every value
// too, for grad_partial.wgsl.
var<private> head: array<f32, HEAD_LEN>;
fn hd(k: u32) -> f32 { return head[k - HEAD0]; }
fn hd_set(rb: u32, k: u32, v: f32) {
    head[k - HEAD0] = v;
    rec[ri(rb, k)] = v;
}

// The matrix-vector products of the head: output o of a block is sum_{k < n} W[a + o * so + k * sk]
// hd(x + k). mv8: the 8 outputs o0 .. o0 + 7 at once (one read of each input, w8_WM along o,
// nn_fetch_*.wgsl); mv1: one output.
fn mv8(rb: u32, a: u32, so: u32, sk: u32, n: u32, x: u32, o0: u32) -> array<f32, 8> {
    var acc = array<f32, 8>();
    let w = a + o0 * so;
    // the inputs in blocks of 8 written out: constant indices into the head's private mirror,
    // which lavapipe keeps on the stack (an index that varies at run time is a gather there)
    for (var k = 0u; k + 8u <= n; k += 8u) {
        acc = axpy8(acc, w8_WM(w + k * sk, so), hd(x + k));
        acc = axpy8(acc, w8_WM(w + (k + 1u) * sk, so), hd(x + k + 1u));
        acc = axpy8(acc, w8_WM(w + (k + 2u) * sk, so), hd(x + k + 2u));
        acc = axpy8(acc, w8_WM(w + (k + 3u) * sk, so), hd(x + k + 3u));
        acc = axpy8(acc, w8_WM(w + (k + 4u) * sk, so), hd(x + k + 4u));
        acc = axpy8(acc, w8_WM(w + (k + 5u) * sk, so), hd(x + k + 5u));
        acc = axpy8(acc, w8_WM(w + (k + 6u) * sk, so), hd(x + k + 6u));
        acc = axpy8(acc, w8_WM(w + (k + 7u) * sk, so), hd(x + k + 7u));
    }
    for (var k = n / 8u * 8u; k < n; k++) { acc = axpy8(acc, w8_WM(w + k * sk, so), hd(x + k)); }
    return acc;
}
fn mv1(rb: u32, a: u32, so: u32, sk: u32, n: u32, x: u32, o: u32) -> f32 {
    var acc = 0.0;
    for (var k = 0u; k < n; k++) { acc += WM(a + o * so + k * sk) * hd(x + k); }
    return acc;
}

// yout + i <- b[i] + sum_j W[i, j] hd(xin + j)   (the pre-activation)
fn dense_fwd(rb: u32, w: u32, b: u32, nin: u32, nout: u32, xin: u32, yout: u32) {
    var i = 0u;
    for (; i + 8u <= nout; i += 8u) {
        let acc = mv8(rb, w, nin, 1u, nin, xin, i);
        for (var c = 0u; c < 8u; c++) { hd_set(rb, yout + i + c, WM(b + i + c) + acc[c]); }
    }
    for (; i < nout; i++) { hd_set(rb, yout + i, WM(b + i) + mv1(rb, w, nin, 1u, nin, xin, i)); }
}

// out + j <- relu(hd(pre + j)) * mask(site0 + j)   (the next layer's input)
fn relu_drop(rb: u32, pre: u32, out: u32, n: u32, sample: u32, site0: u32) {
    for (var j = 0u; j < n; j++) {
        let m = drop_mask(up.seed, up.iteration, sample, site0 + j);
        hd_set(rb, out + j, max(hd(pre + j), 0.0) * m);
    }
}

// Backward of `dense_fwd` followed by `relu_drop`: given the deltas dL/dpre at `dl_out`
// [nout], write dL/dpre of the previous layer at `dl_in` [nin] (overwriting its pre-activation):
// (W^T delta)_j * mask_j where the kept ReLU output `a_in` is positive, else 0. (The input a is
// relu(pre) * mask, so a > 0 exactly where both the ReLU and the mask let the gradient through.)
fn dense_relu_back(rb: u32, w: u32, nin: u32, nout: u32, dl_out: u32, a_in: u32, dl_in: u32) {
    var j = 0u;
    for (; j + 8u <= nin; j += 8u) {
        let acc = mv8(rb, w, 1u, nin, nout, dl_out, j);
        for (var c = 0u; c < 8u; c++) {
            hd_set(rb, dl_in + j + c, select(0.0, acc[c] * INV_KEEP, hd(a_in + j + c) > 0.0));
        }
    }
    for (; j < nin; j++) {
        let acc = mv1(rb, w, 1u, nin, nout, dl_out, j);
        hd_set(rb, dl_in + j, select(0.0, acc * INV_KEEP, hd(a_in + j) > 0.0));
    }
}
