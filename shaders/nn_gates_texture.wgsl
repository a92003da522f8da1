// The train forward's gate record of one unit, (r, z, n, the n gate's hidden part
// W_hn h + b_hn), as one texel of the gate texture, for adapters of the CPU type
// (gpu::nn::TapeRead::Texture): on lavapipe the backward's texel fetch of the four costs about
// a tenth of four storage loads. The train entry point writes it (gates_out), the backward
// reads it (gates_in): two views of one texture at one binding, each used by one entry point.
// Texel index, tile-major and field-major like the tape: (tile * GATES + (l * N + t) * H + u) *
// TILE + b, in rows of TAPE_TW texels. The backward writes the deltas into the tape's gate fields.
const GATES: u32 = L * N * H;
@group(0) @binding(9) var gates_out: texture_storage_2d<rgba32float, write>;
@group(0) @binding(9) var gates_in: texture_2d<f32>;
fn gate_texel(b: u32, l: u32, t: u32, u: u32) -> vec2<u32> {
    // tape_base / REC * GATES = tile * GATES * TILE
    let i = tape_base / REC * GATES + ((l * N + t) * H + u) * TILE + b;
    return vec2<u32>(i % TAPE_TW, i / TAPE_TW);
}
fn gate_set(b: u32, l: u32, t: u32, u: u32, v: vec4<f32>) {
    textureStore(gates_out, gate_texel(b, l, t, u), v);
}
fn gate(b: u32, l: u32, t: u32, u: u32) -> vec4<f32> {
    return textureLoad(gates_in, gate_texel(b, l, t, u), 0);
}
