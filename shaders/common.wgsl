// The prelude of every kernel (src/gpu/shader.rs, `compose`). The host generates, before it:
// `const WG: u32` (the workgroup size, gpu::shader::WORKGROUP_SIZE; kernels use
// @workgroup_size(WG)) and the constants of the kernel family.

// The linear invocation index of a dispatch of WG-invocation workgroups whose grid is split
// over y above 65535 workgroups (gpu::kernel::dispatch_grid); kernels bounds-check it.
fn linear_id(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WG;
}

// The moves of the 8 actions in the paper's order [N, S, W, E, NW, NE, SW, SE] (src/map/grid.rs
// `ACTIONS`), for the env kernels and the route: dx + 1 and dy + 1, 2 bits per action (no
// dynamically indexed private arrays).
fn action_dx(a: u32) -> i32 {
    // dx: N 0, S 0, W -1, E 1, NW -1, NE 1, SW -1, SE 1
    return i32((0x8885u >> (2u * a)) & 3u) - 1;
}

fn action_dy(a: u32) -> i32 {
    // dy: N -1, S 1, W 0, E 0, NW -1, NE -1, SW 1, SE 1
    return i32((0xA058u >> (2u * a)) & 3u) - 1;
}
