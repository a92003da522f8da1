// The gru model in train mode, one invocation per sample, on its tape (field k at
// rec[ri(bl, k)], layout in nn_common.wgsl). The forward records what the backward needs (step
// t's new state is the h_prev of step t + 1 and, with dropout applied, the x of layer l + 1;
// each unit's gates through gate_set, nn_gates_*.wgsl: in the tape's gate fields, or a texture
// on software adapters); it computes from private copies and reads the tape back only where a
// dispatch starts, so the steps can be split over several dispatches (see gru.wgsl). The
// backward (BPTT over the window) turns the recorded gates into deltas in the tape's gate
// fields, carrying dL/dh and dL/dx in the tape's carry fields. The gradient itself is summed
// from the tapes by grad_partial.wgsl. Dropout: on the inputs of layers l >= 1 and after the
// ReLU.

// The train forward's working values in private memory (a storage access costs lavapipe about
// ten times a private one): the tape is written for the backward but not read back here.
// tr_h: every layer's state [LH]; tr_x0: layer 0's input at the current step (the window's,
// read once); tr_xn: the next layer's input (the new state with dropout); tr_hn: one layer's
// new state, written back after all its units (they read the old one).
var<private> tr_h: array<f32, LH>;
var<private> tr_x0: array<f32, D>;
var<private> tr_xn: array<f32, H>;
var<private> tr_hn: array<f32, H>;

// Input j of layer l at the current step: the window's for layer 0, else layer l - 1's new
// state with dropout.
fn train_x(l: u32, j: u32) -> f32 {
    if (l == 0u) { return tr_x0[j]; }
    return tr_xn[j];
}

// Forward steps t0 .. t1 - 1 of local sample bl (global index bg). The dot products take 8
// weights at a time (w8_WM, nn_fetch_*.wgsl). A dispatch that starts later than step 0 takes
// each layer's state from the tape (step t0's h_prev, which step t0 - 1 recorded). The units
// only compute (train_unit); what a layer's new state feeds (the tape, the next layer, the
// head) is written after all its units, so that no unit branches (on lavapipe code under a
// branch inside a loop is masked; the train stage measured 38.7 against 40.1 ms at B = 4096).
fn train_steps(bl: u32, bg: u32, t0: u32, t1: u32) {
    for (var l = 0u; l < L; l++) {
        let hp = block(l, t0) + in_size(l);
        for (var j = 0u; j < H; j++) {
            if (t0 == 0u) {
                tr_h[l * H + j] = 0.0;
                rec[ri(bl, hp + j)] = 0.0;
            } else {
                tr_h[l * H + j] = rec[ri(bl, hp + j)];
            }
        }
    }
    for (var t = t0; t < t1; t++) {
        // layer 0's input, also on the tape (a layer above records its input below)
        for (var j = 0u; j < D; j++) {
            let x = win[(bg * N + t) * D + j];
            tr_x0[j] = x;
            rec[ri(bl, block(0u, t) + j)] = x;
        }
        for (var l = 0u; l < L; l++) {
            let inp = in_size(l);
            let hb = l * H;
            let wih = off_wih(l);
            let whh = off_whh(l);
            let bih = off_bih(l);
            let bhh = off_bhh(l);
            // 8 units at a time: one read of each input and state value per block of 8
            for (var u0 = 0u; u0 + 8u <= H; u0 += 8u) {
                var ar = array<f32, 8>(); var az = array<f32, 8>(); var an = array<f32, 8>();
                let ri_ = wih + u0 * inp;
                for (var j = 0u; j < inp; j++) {
                    let x = train_x(l, j);
                    ar = axpy8(ar, w8_WM(ri_ + j, inp), x);
                    az = axpy8(az, w8_WM(ri_ + H * inp + j, inp), x);
                    an = axpy8(an, w8_WM(ri_ + 2u * H * inp + j, inp), x);
                }
                var hr = array<f32, 8>(); var hz = array<f32, 8>(); var hh = array<f32, 8>();
                let rh = whh + u0 * H;
                for (var j = 0u; j < H; j++) {
                    let h = tr_h[hb + j];
                    hr = axpy8(hr, w8_WM(rh + j, H), h);
                    hz = axpy8(hz, w8_WM(rh + H * H + j, H), h);
                    hh = axpy8(hh, w8_WM(rh + 2u * H * H + j, H), h);
                }
                // constant indices into the block's sums (see eval_unit in gru.wgsl)
                // the block's biases, 8 at a time (a scalar load of a weight is a gather)
                let bir = w8_WM(bih + u0, 1u); let biz = w8_WM(bih + H + u0, 1u); let bin = w8_WM(bih + 2u * H + u0, 1u);
                let bhr = w8_WM(bhh + u0, 1u); let bhz = w8_WM(bhh + H + u0, 1u); let bhn = w8_WM(bhh + 2u * H + u0, 1u);
                train_unit(bl, l, t, u0, vec3<f32>(ar[0], az[0], an[0]), vec3<f32>(hr[0], hz[0], hh[0]), vec3<f32>(bir[0], biz[0], bin[0]), vec3<f32>(bhr[0], bhz[0], bhn[0]));
                train_unit(bl, l, t, u0 + 1u, vec3<f32>(ar[1], az[1], an[1]), vec3<f32>(hr[1], hz[1], hh[1]), vec3<f32>(bir[1], biz[1], bin[1]), vec3<f32>(bhr[1], bhz[1], bhn[1]));
                train_unit(bl, l, t, u0 + 2u, vec3<f32>(ar[2], az[2], an[2]), vec3<f32>(hr[2], hz[2], hh[2]), vec3<f32>(bir[2], biz[2], bin[2]), vec3<f32>(bhr[2], bhz[2], bhn[2]));
                train_unit(bl, l, t, u0 + 3u, vec3<f32>(ar[3], az[3], an[3]), vec3<f32>(hr[3], hz[3], hh[3]), vec3<f32>(bir[3], biz[3], bin[3]), vec3<f32>(bhr[3], bhz[3], bhn[3]));
                train_unit(bl, l, t, u0 + 4u, vec3<f32>(ar[4], az[4], an[4]), vec3<f32>(hr[4], hz[4], hh[4]), vec3<f32>(bir[4], biz[4], bin[4]), vec3<f32>(bhr[4], bhz[4], bhn[4]));
                train_unit(bl, l, t, u0 + 5u, vec3<f32>(ar[5], az[5], an[5]), vec3<f32>(hr[5], hz[5], hh[5]), vec3<f32>(bir[5], biz[5], bin[5]), vec3<f32>(bhr[5], bhz[5], bhn[5]));
                train_unit(bl, l, t, u0 + 6u, vec3<f32>(ar[6], az[6], an[6]), vec3<f32>(hr[6], hz[6], hh[6]), vec3<f32>(bir[6], biz[6], bin[6]), vec3<f32>(bhr[6], bhz[6], bhn[6]));
                train_unit(bl, l, t, u0 + 7u, vec3<f32>(ar[7], az[7], an[7]), vec3<f32>(hr[7], hz[7], hh[7]), vec3<f32>(bir[7], biz[7], bin[7]), vec3<f32>(bhr[7], bhz[7], bhn[7]));
            }
            // the units past the last block of 8, one at a time
            for (var u = H / 8u * 8u; u < H; u++) {
                let ri_ = wih + u * inp;
                var ax = vec3<f32>(0.0);
                for (var j = 0u; j < inp; j++) {
                    ax += vec3<f32>(WM(ri_ + j), WM(ri_ + H * inp + j), WM(ri_ + 2u * H * inp + j)) * train_x(l, j);
                }
                let rh = whh + u * H;
                var ah = vec3<f32>(0.0);
                for (var j = 0u; j < H; j++) {
                    ah += vec3<f32>(WM(rh + j), WM(rh + H * H + j), WM(rh + 2u * H * H + j)) * tr_h[hb + j];
                }
                train_unit(bl, l, t, u, ax, ah, vec3<f32>(WM(bih + u), WM(bih + H + u), WM(bih + 2u * H + u)), vec3<f32>(WM(bhh + u), WM(bhh + H + u), WM(bhh + 2u * H + u)));
            }
            // the new state: the h_prev of step t + 1 and the x of layer l + 1 (with dropout) or,
            // from the last layer, the head's input after the last step. Stores without a branch
            // (see above): one that has no field goes to the carry fields, which the head's
            // backward overwrites (head_backward).
            let last = t + 1u == N;
            let top = l + 1u == L;
            let h_next = select(block(l, t + 1u) + inp, CARRY, last);
            let x_next = select(block(l + 1u, t), select(CARRY, IN0, last), top);
            for (var u = 0u; u < H; u++) {
                let hn = tr_hn[u];
                tr_h[hb + u] = hn;
                rec[ri(bl, h_next + u)] = hn;
                let xn = select(hn * drop_mask(up.seed, up.iteration, bg, (l * N + t) * H + u), hn, top);
                tr_xn[u] = xn;
                rec[ri(bl, x_next + u)] = xn;
            }
        }
    }
}

// Unit u of layer l at step t from its gates' input sums ax = (W_ih x)(r, z, n) and
// ah = (W_hh h)(r, z, n) and its biases bi = b_ih (r, z, n), bh = b_hh (r, z, n): records r, z,
// n and the n gate's hidden part, and leaves the new state in tr_hn.
fn train_unit(bl: u32, l: u32, t: u32, u: u32, ax: vec3<f32>, ah: vec3<f32>, bi: vec3<f32>, bh: vec3<f32>) {
    let r = sigmoid(bi.x + ax.x + bh.x + ah.x);
    let z = sigmoid(bi.y + ax.y + bh.y + ah.y);
    let hnv = bh.z + ah.z;
    let nn = tanh_f(bi.z + ax.z + r * hnv);
    gate_set(bl, l, t, u, vec4<f32>(r, z, nn, hnv));
    tr_hn[u] = (1.0 - z) * nn + z * tr_h[l * H + u];
}

// The head after the last step (train.wgsl's `head_loss`, a dispatch of its own): its input from
// the tape, Q ends up in tape fields DQ ...
fn train_head(bl: u32, bg: u32) {
    for (var u = 0u; u < H; u++) { head[IN0 + u - HEAD0] = rec[ri(bl, IN0 + u)]; }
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
    var j = 0u;
    for (; j + 8u <= H; j += 8u) {
        let acc = mv8(bl, DW0, 1u, H, F, DL0, j);
        for (var c = 0u; c < 8u; c++) { rec[ri(bl, dh + j + c)] = acc[c]; }
    }
    for (; j < H; j++) { rec[ri(bl, dh + j)] = mv1(bl, DW0, 1u, H, F, DL0, j); }
}

// The backward's carry in private memory during a dispatch: dL/dh of every layer [LH], dL/dx
// of the layer above [H]; and one layer's deltas d_r d_z d_n d_hn [4H]. The carry goes through
// the tape's carry fields between dispatches.
var<private> bw_dh: array<f32, LH>;
var<private> bw_dx: array<f32, H>;
var<private> bw_d: array<f32, H4>;

// W^T d for a gate matrix W [3H, H] at `w` and the layer's deltas bw_d: output j + c (c < 8) of
// bw_wt8, output j of bw_wt1, summed over the 3H gate rows k in order. With `hn` the n rows take
// d_hn (W_hh acts on the n gate's hidden part, which sits H further on), else d_n (W_ih).
fn bw_wt8(w: u32, j: u32, hn: bool) -> array<f32, 8> {
    var acc = array<f32, 8>();
    // rows k in blocks of 8 written out: constant indices into bw_d (an index that varies at run
    // time costs lavapipe a gather from the stack; the backward measured 50 against 55 ms at
    // B = 4096 with one lavapipe thread). BW_ROWS8: the rows so taken, all of them where no
    // block straddles the n gate's start 2H (H a multiple of 4), none otherwise.
    for (var k = 0u; k + 8u <= BW_ROWS8; k += 8u) {
        let o = k + select(0u, H, hn && k >= 2u * H);
        acc = axpy8(acc, w8_WM(w + k * H + j, 1u), bw_d[o]);
        acc = axpy8(acc, w8_WM(w + (k + 1u) * H + j, 1u), bw_d[o + 1u]);
        acc = axpy8(acc, w8_WM(w + (k + 2u) * H + j, 1u), bw_d[o + 2u]);
        acc = axpy8(acc, w8_WM(w + (k + 3u) * H + j, 1u), bw_d[o + 3u]);
        acc = axpy8(acc, w8_WM(w + (k + 4u) * H + j, 1u), bw_d[o + 4u]);
        acc = axpy8(acc, w8_WM(w + (k + 5u) * H + j, 1u), bw_d[o + 5u]);
        acc = axpy8(acc, w8_WM(w + (k + 6u) * H + j, 1u), bw_d[o + 6u]);
        acc = axpy8(acc, w8_WM(w + (k + 7u) * H + j, 1u), bw_d[o + 7u]);
    }
    for (var k = BW_ROWS8 / 8u * 8u; k < 3u * H; k++) {
        acc = axpy8(acc, w8_WM(w + k * H + j, 1u), bw_d[k + select(0u, H, hn && k >= 2u * H)]);
    }
    return acc;
}
// 3H where H % 4 == 0 (2H then a multiple of 8), else 0 (see bw_wt8)
const BW_ROWS8: u32 = select(0u, 3u * H, H % 4u == 0u);
fn bw_wt1(w: u32, j: u32, hn: bool) -> f32 {
    var acc = 0.0;
    for (var k = 0u; k < 3u * H; k++) { acc += WM(w + k * H + j) * bw_d[k + select(0u, H, hn && k >= 2u * H)]; }
    return acc;
}

// Backward steps t1 - 1 down to t0 of local sample bl.
fn backward_steps(bl: u32, bg: u32, t0: u32, t1: u32) {
    let dx = CARRY + LH;
    for (var k = 0u; k < LH; k++) { bw_dh[k] = rec[ri(bl, CARRY + k)]; }
    for (var k = 0u; k < H; k++) { bw_dx[k] = rec[ri(bl, dx + k)]; }
    for (var tt = t0; tt < t1; tt++) {
        let t = t0 + t1 - 1u - tt;
        for (var ll = 0u; ll < L; ll++) {
            let l = L - 1u - ll;
            let blk = block(l, t);
            let inp = in_size(l);
            let hp = blk + inp;
            let g = hp + H;
            let dh = l * H;
            if (l + 1u < L) {
                for (var j = 0u; j < H; j++) {
                    let m = drop_mask(up.seed, up.iteration, bg, (l * N + t) * H + j);
                    bw_dh[dh + j] += bw_dx[j] * m;
                }
            }
            for (var u = 0u; u < H; u++) {
                let gu = gate(bl, l, t, u);
                let r = gu.x;
                let z = gu.y;
                let nn = gu.z;
                let hn = gu.w;
                let d = bw_dh[dh + u];
                let dnn = d * (1.0 - z);
                let dz = d * (rec[ri(bl, hp + u)] - nn);
                let dan = dnn * (1.0 - nn * nn);
                let dr = dan * hn;
                bw_d[u] = dr * r * (1.0 - r);
                bw_d[H + u] = dz * z * (1.0 - z);
                bw_d[2u * H + u] = dan;
                bw_d[3u * H + u] = dan * r;
                // dL/dh_prev through the state path; the gates' part is added below
                bw_dh[dh + u] = d * z;
            }
            // the deltas onto the tape, 8 at a time written out (constant indices into bw_d)
            for (var k = 0u; k + 8u <= H4; k += 8u) {
                rec[ri(bl, g + k)] = bw_d[k];
                rec[ri(bl, g + k + 1u)] = bw_d[k + 1u];
                rec[ri(bl, g + k + 2u)] = bw_d[k + 2u];
                rec[ri(bl, g + k + 3u)] = bw_d[k + 3u];
                rec[ri(bl, g + k + 4u)] = bw_d[k + 4u];
                rec[ri(bl, g + k + 5u)] = bw_d[k + 5u];
                rec[ri(bl, g + k + 6u)] = bw_d[k + 6u];
                rec[ri(bl, g + k + 7u)] = bw_d[k + 7u];
            }
            for (var k = H4 / 8u * 8u; k < H4; k++) { rec[ri(bl, g + k)] = bw_d[k]; }
            // dL/dh_prev += W_hh^T (d_r, d_z, d_hn), 8 outputs at a time, then one by one
            let whh = off_whh(l);
            var j = 0u;
            for (; j + 8u <= H; j += 8u) {
                let acc = bw_wt8(whh, j, true);
                for (var c = 0u; c < 8u; c++) { bw_dh[dh + j + c] += acc[c]; }
            }
            for (; j < H; j++) { bw_dh[dh + j] += bw_wt1(whh, j, true); }
            // dL/dx = W_ih^T (d_r, d_z, d_n), for the layer below
            if (l > 0u) {
                let wih = off_wih(l);
                j = 0u;
                for (; j + 8u <= H; j += 8u) {
                    let acc = bw_wt8(wih, j, false);
                    for (var c = 0u; c < 8u; c++) { bw_dx[j + c] = acc[c]; }
                }
                for (; j < H; j++) { bw_dx[j] = bw_wt1(wih, j, false); }
            }
        }
    }
    // the next dispatch (earlier steps) goes on from here
    if (t0 > 0u) {
        for (var k = 0u; k < LH; k++) { rec[ri(bl, CARRY + k)] = bw_dh[k]; }
        for (var k = 0u; k < H; k++) { rec[ri(bl, dx + k)] = bw_dx[k]; }
    }
}
