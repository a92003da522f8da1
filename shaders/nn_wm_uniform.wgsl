// The main net's weights [P] in a uniform buffer (the net fits max_uniform_buffer_binding_size;
// about 4x faster than storage on lavapipe), packed in vec4s; WM(i) is weight i.
@group(0) @binding(0) var<uniform> wm: array<vec4<f32>, PV4>;
fn WM(i: u32) -> f32 { return wm[i >> 2u][i & 3u]; }
// which slice of an eval state buffer holds this net's recurrent state (gru.wgsl)
const NET_WM: u32 = 0u;
