// The main net's weights [P] in a read-only storage buffer (larger nets); WM(i) is weight i.
@group(0) @binding(0) var<storage, read> wm: array<f32>;
fn WM(i: u32) -> f32 { return wm[i]; }
// which slice of an eval state buffer holds this net's recurrent state (gru.wgsl)
const NET_WM: u32 = 0u;
