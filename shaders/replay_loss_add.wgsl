// acc = [sum, compensation, 0, 0]: add the last update's mean loss (stats[2]) with Kahan
// compensation. One invocation (the first of one workgroup): no float atomics, no readback per
// update.
@group(0) @binding(0) var<storage, read> stats: array<f32>;
@group(0) @binding(1) var<storage, read_write> acc: array<f32>;

@compute @workgroup_size(WG)
fn loss_add(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x != 0u || gid.y != 0u) { return; }
    let y = stats[2] - acc[1];
    let t = acc[0] + y;
    acc[1] = (t - acc[0]) - y;
    acc[0] = t;
}
