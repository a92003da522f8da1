// grad_partial.wgsl's reads of the tapes, from their storage buffer; tape4(i) is vec4 i (4
// samples of one field).
@group(0) @binding(2) var<storage, read> rec: array<vec4<f32>>;
fn tape4(i: u32) -> vec4<f32> { return rec[i]; }
