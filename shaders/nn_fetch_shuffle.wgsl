// Weight fetch of the dot products through subgroup shuffles, for adapters of the CPU type
// (lavapipe): there a load at an index that is the same for every invocation still costs a
// gather of all 8 lanes, so each of 8 consecutive invocations loads a different weight and
// every invocation takes all 8 from their lanes (about 1.6-2.3x the plain fetch's rate in a
// measurement on this adapter). Needs subgroups of FETCH_SG >= 8 consecutive invocations (the
// host checks the adapter's subgroup sizes) and all of them active: the kernels never return
// early. A template (see gru.wgsl): w8_WGT(a, s) is the 8 weights W[a + c * s], c = 0 .. 7.
fn w8_WGT(a: u32, s: u32) -> array<f32, 8> {
    let lane = fetch_lane % FETCH_SG;
    let b = lane & ~7u;
    let v = WGT(a + (lane & 7u) * s);
    return array<f32, 8>(
        subgroupShuffle(v, b), subgroupShuffle(v, b + 1u), subgroupShuffle(v, b + 2u), subgroupShuffle(v, b + 3u),
        subgroupShuffle(v, b + 4u), subgroupShuffle(v, b + 5u), subgroupShuffle(v, b + 6u), subgroupShuffle(v, b + 7u),
    );
}
