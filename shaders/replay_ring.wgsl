// Ring helpers of the kernels that read the ring (replay_act_window, replay_gather.wgsl: they
// declare `rp`). The ring itself, read as raw u32 words, may be split over several bindings:
// the host generates their declarations and `fn ring_word(slot: u32, w: u32) -> u32`, word w
// of ring slot `slot` (src/gpu/replay.rs, src/gpu/split.rs). Fields of o_t start at word T_OBS,
// those of the true o_{t+1} at T_NEXT.

// The slot i steps earlier of the same env as `slot`, wrapping (Ring::sample_windows).
fn back(slot: u32, i: u32) -> u32 {
    let cap = rp.rows * rp.envs;
    return (slot + cap - (i % rp.rows) * rp.envs) % cap;
}

// The two occupancy words at word w of ring slot `slot` (the patch words at T_OCC or
// T_NEXT_OCC, the visit words 2 words later).
fn ring_occupancy(slot: u32, w: u32) -> vec2<u32> {
    return vec2<u32>(ring_word(slot, w), ring_word(slot, w + 1u));
}
