// Weight fetch of the dot products, plain: each invocation loads the weights itself (every
// invocation at the same address: a broadcast on a GPU). A template (see gru.wgsl): w8_WGT(a, s)
// is the 8 weights W[a + c * s], c = 0 .. 7.
fn w8_WGT(a: u32, s: u32) -> array<f32, 8> {
    return array<f32, 8>(WGT(a), WGT(a + s), WGT(a + 2u * s), WGT(a + 3u * s), WGT(a + 4u * s), WGT(a + 5u * s), WGT(a + 6u * s), WGT(a + 7u * s));
}
