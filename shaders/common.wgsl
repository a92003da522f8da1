// The prelude of every kernel (src/gpu/shader.rs, `compose`). The host generates, before it:
// `const WG: u32` (the workgroup size, gpu::shader::WORKGROUP_SIZE; kernels use
// @workgroup_size(WG)) and the constants of the kernel family.

// The linear invocation index of a dispatch of WG-invocation workgroups whose grid is split
// over y above 65535 workgroups (gpu::kernel::dispatch_grid); kernels bounds-check it.
fn linear_id(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WG;
}
