// The train forward's gate record of one unit, (r, z, n, the n gate's hidden part
// W_hn h + b_hn), in the tape's gate fields (gru_train.wgsl), where the backward reads it and
// then writes the unit's deltas over it (gpu::nn::TapeRead::Storage).
fn gate_field(l: u32, t: u32, u: u32) -> u32 {
    return block(l, t) + in_size(l) + H + u;
}
fn gate_set(b: u32, l: u32, t: u32, u: u32, v: vec4<f32>) {
    let g = gate_field(l, t, u);
    rec[ri(b, g)] = v.x;
    rec[ri(b, g + H)] = v.y;
    rec[ri(b, g + 2u * H)] = v.z;
    rec[ri(b, g + 3u * H)] = v.w;
}
fn gate(b: u32, l: u32, t: u32, u: u32) -> vec4<f32> {
    let g = gate_field(l, t, u);
    return vec4<f32>(rec[ri(b, g)], rec[ri(b, g + H)], rec[ri(b, g + 2u * H)], rec[ri(b, g + 3u * H)]);
}
