// target <- target + tau * (main - target) over the P = count parameters.
@group(0) @binding(0) var<uniform> rp: Replay;
@group(0) @binding(1) var<storage, read> w: array<f32>;
@group(0) @binding(2) var<storage, read_write> wt: array<f32>;

@compute @workgroup_size(WG)
fn polyak(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let p = linear_id(gid, nwg);
    if (p >= rp.count) { return; }
    wt[p] += rp.tau * (w[p] - wt[p]);
}
