// Eval forward of the main net: Q [count, A] for windows win [count, N, D].
// Binding 0 (the weights, WM) is declared by the host.
struct Chunk { count: u32, offset: u32, accumulate: u32, stride: u32 }
@group(0) @binding(1) var<uniform> chunk: Chunk;
@group(0) @binding(2) var<storage, read> win: array<f32>;
@group(0) @binding(3) var<storage, read_write> q_out: array<f32>;

@compute @workgroup_size(64)
fn forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 64u;
    if (i >= chunk.count) { return; }
    let q = qnet_M(i);
    for (var k = 0u; k < A; k++) { q_out[i * A + k] = q[k]; }
}
