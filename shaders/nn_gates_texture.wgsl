// The train forward's gate record of one unit, (r, z, n, the n gate's hidden part
// W_hn h + b_hn), for adapters of the CPU type (gpu::nn::TapeRead::Texture): the train entry
// point writes it as one vec4 of a storage buffer (gates_out), the host copies that buffer into
// the gate texture, and the backward reads it as one texel (gates_in): on lavapipe that texel
// fetch costs about a tenth of four storage loads, and the vec4 stores plus the copy less than
// the texture's own stores. Two bindings at one slot, each used by one entry point.
// Index, tile-major and field-major like the tape: (tile * GATES + (l * N + t) * H + u) * TILE
// + b, in rows of TAPE_TW texels in the texture. The backward writes the deltas into the tape's
// gate fields.
const GATES: u32 = L * N * H;
@group(0) @binding(9) var<storage, read_write> gates_out: array<vec4<f32>>;
@group(0) @binding(9) var gates_in: texture_2d<f32>;
fn gate_index(b: u32, l: u32, t: u32, u: u32) -> u32 {
    // tape_base / REC * GATES = tile * GATES * TILE
    return tape_base / REC * GATES + ((l * N + t) * H + u) * TILE + b;
}
fn gate_set(b: u32, l: u32, t: u32, u: u32, v: vec4<f32>) {
    gates_out[gate_index(b, l, t, u)] = v;
}
fn gate(b: u32, l: u32, t: u32, u: u32) -> vec4<f32> {
    let i = gate_index(b, l, t, u);
    return textureLoad(gates_in, vec2<u32>(i % TAPE_TW, i / TAPE_TW), 0);
}
