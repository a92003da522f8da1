// total[0] = the sum of the partials in order (one invocation). Composed after env.wgsl.
@group(0) @binding(0) var<uniform> p: StepParams;
@group(0) @binding(1) var<storage, read> partials: array<EnvStats>;
@group(0) @binding(2) var<storage, read_write> total: array<EnvStats>;

@compute @workgroup_size(WG)
fn stats_total(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x != 0u || gid.y != 0u) { return; }
    let chunks = (p.n + STATS_CHUNK - 1u) / STATS_CHUNK;
    var acc = EnvStats(0u, 0u, 0u, 0u, 0u, 0.0, 0.0, 0u);
    for (var c = 0u; c < chunks; c++) {
        acc = add_stats(acc, partials[c]);
    }
    total[0] = acc;
}
