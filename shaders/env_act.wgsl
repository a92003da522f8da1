// Epsilon-greedy actions from Q [N, 8] (src/env/cpu.rs `act_one`); safe random actions among
// the free moves of the step's collision rule (`free_moves`, movers included). Composed after
// env.wgsl and env_movers.wgsl.
@group(0) @binding(0) var<uniform> ap: ActParams;
@group(0) @binding(1) var<storage, read> state: array<EnvState>;
@group(0) @binding(2) var<storage, read> q: array<f32>;
@group(0) @binding(3) var<storage, read_write> actions: array<u32>;
@group(0) @binding(4) var<uniform> p: StepParams;
@group(0) @binding(5) var<storage, read> maps: array<MapInfo>;
@group(0) @binding(6) var<storage, read> cells: array<Cell>;
@group(0) @binding(7) var<storage, read> mover_ranges: array<vec2<u32>>;
@group(0) @binding(8) var<storage, read> movers: array<MoverRec>;
@group(0) @binding(9) var<storage, read> mover_cells: array<u32>;

@compute @workgroup_size(WG)
fn act_one(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = linear_id(gid, nwg);
    if (e >= ap.n) { return; }
    let k = state[e].iteration;
    let u = unit_f32(hash4(ap.seed, k, e, PURPOSE_EPSILON));
    if (u < ap.epsilon) {
        let h = hash4(ap.seed, k, e, PURPOSE_RANDOM_ACTION);
        var free = 0u;
        if (ap.safe != 0u) {
            let s = state[e];
            free = free_moves(maps[s.map], s.map, s.x, s.y, s.step);
        }
        let count = countOneBits(free);
        if (ap.safe == 0u || count == 0u) {
            actions[e] = h % 8u;
            return;
        }
        var pick = h % count;
        for (var a = 0u; a < 8u; a++) {
            if (((free >> a) & 1u) != 0u) {
                if (pick == 0u) {
                    actions[e] = a;
                    return;
                }
                pick -= 1u;
            }
        }
    }
    let base = e * 8u;
    var best = 0u;
    var best_q = q[base];
    for (var a = 1u; a < 8u; a++) {
        let v = q[base + a];
        if (v > best_q) {
            best = a;
            best_q = v;
        }
    }
    actions[e] = best;
}
