// The eval state buffer of the eval forward kernels (nn_forward, td_target; they declare `st`):
// the recurrent state of every layer [LH] of each of 2 nets where one dispatch of a split
// forward leaves it for the next (gru.wgsl), in blocks of TILE slots, field-major within a block
// so that neighbouring invocations touch neighbouring addresses: value k of net `net` for slot i
// at (i / TILE) * 2 * LH * TILE + (net * LH + k) * TILE + i % TILE.
fn hs_index(net: u32, i: u32, k: u32) -> u32 {
    return (i / TILE) * (2u * LH * TILE) + (net * LH + k) * TILE + i % TILE;
}
fn hs(net: u32, i: u32, k: u32) -> f32 {
    return st[hs_index(net, i, k)];
}
fn hs_set(net: u32, i: u32, k: u32, v: f32) {
    st[hs_index(net, i, k)] = v;
}

// Layer 0's input at the current step of the eval forward (gru.wgsl's eval_x): window xi's step
// t, read once per step (in the TD target, once for both nets).
var<private> ev_x0: array<f32, D>;
fn eval_read_x0(xi: u32, t: u32) {
    for (var j = 0u; j < D; j++) { ev_x0[j] = win[(xi * N + t) * D + j]; }
}
