// The eval state buffer of the eval forward kernels (nn_forward, td_target; they declare `st`
// and the pass `ps`): the recurrent state of every layer [LH] of each net, in two halves by
// step parity (gru.wgsl), field-major so that neighbouring invocations touch neighbouring
// addresses: value k of half p of net `net` for slot i at ((net * 2 + p) * LH + k) * ps.slots + i.
fn hs(net: u32, i: u32, p: u32, k: u32) -> f32 {
    return st[((net * 2u + p) * LH + k) * ps.slots + i];
}
fn hs_set(net: u32, i: u32, p: u32, k: u32, v: f32) {
    st[((net * 2u + p) * LH + k) * ps.slots + i] = v;
}
