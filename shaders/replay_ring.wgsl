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

// Float c of the field of bits that starts at word w of ring slot `slot` (the patch words at
// T_OCC or T_NEXT_OCC, the visit words PATCH_WORDS words later): bit c, 0.0 or 1.0.
fn ring_bit(slot: u32, w: u32, c: u32) -> f32 {
    return bit_float(ring_word(slot, w + c / 32u), c);
}
