// The target net's weights [P] in a read-only storage buffer (larger nets); WT(i) is weight i.
@group(0) @binding(1) var<storage, read> wt: array<f32>;
fn WT(i: u32) -> f32 { return wt[i]; }
// which slice of an eval state buffer holds this net's recurrent state (gru.wgsl)
const NET_WT: u32 = 1u;
