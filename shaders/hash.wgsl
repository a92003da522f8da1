// The counter-based hash of src/hash.rs, line for line (u32 arithmetic wraps in WGSL too).
// Prepend this file to any shader that draws random numbers.
const PURPOSE_EPSILON: u32 = 1u;
const PURPOSE_RANDOM_ACTION: u32 = 2u;
const PURPOSE_START_GOAL: u32 = 3u;
const PURPOSE_DROPOUT: u32 = 4u;
const PURPOSE_MAP: u32 = 5u;

fn pcg(v: u32) -> u32 {
    let state = v * 747796405u + 2891336453u;
    let word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

fn hash4(seed: u32, iteration: u32, slot: u32, purpose: u32) -> u32 {
    return pcg(seed ^ pcg(iteration ^ pcg(slot ^ pcg(purpose))));
}

fn unit_f32(h: u32) -> f32 {
    return f32(h >> 8u) * (1.0 / 16777216.0);
}
