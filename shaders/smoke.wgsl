// A trivial kernel proving WGSL runs on the chosen adapter: y[i] = 2 * x[i] + 1.
@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg);
    if (i >= arrayLength(&x)) { return; }
    y[i] = 2.0 * x[i] + 1.0;
}
