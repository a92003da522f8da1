// Global gradient norm, clip factor and mean loss (one workgroup, fixed-order sums), then the
// optimiser step over the flat buffer (nn::optim: SGD or Adam with host-computed coefficients).
// stats = [grad norm, clip scale, mean loss, 0].
@group(0) @binding(0) var<uniform> up: Update;
@group(0) @binding(1) var<storage, read_write> stats: array<f32>;
@group(0) @binding(2) var<storage, read> grad: array<f32>;
@group(0) @binding(3) var<storage, read> loss: array<f32>;
@group(0) @binding(4) var<storage, read_write> w: array<f32>;
@group(0) @binding(5) var<storage, read_write> m: array<f32>;
@group(0) @binding(6) var<storage, read_write> v: array<f32>;

var<workgroup> part_g: array<f32, WG>;
var<workgroup> part_l: array<f32, WG>;

@compute @workgroup_size(WG)
fn grad_norm(@builtin(local_invocation_index) li: u32) {
    var s = 0.0;
    for (var p = li; p < P; p += WG) { let g = grad[p]; s += g * g; }
    var sl = 0.0;
    for (var b = li; b < up.batch; b += WG) { sl += loss[b]; }
    part_g[li] = s;
    part_l[li] = sl;
    workgroupBarrier();
    if (li == 0u) {
        var tg = 0.0;
        var tl = 0.0;
        for (var k = 0u; k < WG; k++) { tg += part_g[k]; tl += part_l[k]; }
        let norm = sqrt(tg);
        var scale = 1.0;
        if (up.clip > 0.0) {
            let c = up.clip / (norm + 1e-6);
            if (c < 1.0) { scale = c; }
        }
        stats[0] = norm;
        stats[1] = scale;
        stats[2] = tl / f32(up.batch);
        stats[3] = 0.0;
    }
}

@compute @workgroup_size(WG)
fn step(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let p = linear_id(gid, nwg);
    if (p >= P) { return; }
    let g = grad[p] * stats[1];
    if (up.optim == 0u) {
        w[p] -= up.lr * g;
        return;
    }
    let mp = up.beta1 * m[p] + (1.0 - up.beta1) * g;
    let vp = up.beta2 * v[p] + (1.0 - up.beta2) * g * g;
    m[p] = mp;
    v[p] = vp;
    let denom = sqrt(vp) / up.bc2_sqrt + up.eps;
    w[p] -= up.step_size * (mp / denom);
}
