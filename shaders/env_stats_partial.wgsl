// partials[c] = the sum of stats over environments c * STATS_CHUNK .. (c + 1) * STATS_CHUNK,
// in index order. Composed after env.wgsl.
@group(0) @binding(0) var<uniform> p: StepParams;
@group(0) @binding(1) var<storage, read> stats: array<EnvStats>;
@group(0) @binding(2) var<storage, read_write> partials: array<EnvStats>;

@compute @workgroup_size(WG)
fn stats_partial(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let c = linear_id(gid, nwg);
    let begin = c * STATS_CHUNK;
    if (begin >= p.n) { return; }
    let end = min(begin + STATS_CHUNK, p.n);
    var acc = EnvStats(0u, 0u, 0u, 0u, 0u, 0.0, 0.0, 0u);
    for (var e = begin; e < end; e++) {
        acc = add_stats(acc, stats[e]);
    }
    partials[c] = acc;
}
