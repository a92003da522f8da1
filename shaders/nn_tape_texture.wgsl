// grad_partial.wgsl's reads of the tapes, from a copy in a 2-D rgba32float texture TAPE_TW
// texels wide (texel i = vec4 i of the tape buffer, row-major), for adapters of the CPU type: on
// lavapipe a storage load is a loop over the lanes, and a vec4 load from storage costs about 11
// times this texel fetch (gpu::nn::TapeRead); tape4(i) is vec4 i (4 samples of one field).
@group(0) @binding(2) var tape_tex: texture_2d<f32>;
fn tape4(i: u32) -> vec4<f32> { return textureLoad(tape_tex, vec2<u32>(i % TAPE_TW, i / TAPE_TW), 0); }
