// The gradient of the whole batch: the partial rows [rows][P] of grad_partial.wgsl summed per
// parameter in a fixed pairwise tree (row pairs, then pairs of pairs, ...; a stack of partial
// sums where level k holds the sum of 2^k consecutive rows). One invocation per parameter.
@group(0) @binding(0) var<uniform> ps: Pass;
@group(0) @binding(1) var<storage, read> partial: array<f32>;
@group(0) @binding(2) var<storage, read_write> grad: array<f32>;

@compute @workgroup_size(WG)
fn grad_sum(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let p = linear_id(gid, nwg);
    if (p >= P) { return; }
    // rows < 2^16: at most 16 levels
    var stack: array<f32, 17>;
    var depth = 0u;
    for (var r = 0u; r < ps.rows; r++) {
        var v = partial[r * P + p];
        // rows 0 ..= r: merge the completed pairs
        var c = r + 1u;
        while ((c & 1u) == 0u) {
            depth -= 1u;
            v = stack[depth] + v;
            c = c >> 1u;
        }
        stack[depth] = v;
        depth += 1u;
    }
    var total = 0.0;
    while (depth > 0u) {
        depth -= 1u;
        total = stack[depth] + total;
    }
    grad[p] = total;
}
