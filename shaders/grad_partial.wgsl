// The gradient of each tile of one wave (see train.wgsl) from its samples' tapes: workgroup
// (x, y) takes WG consecutive parameters of tile ps.first + y (and every X-th block after, for a
// grid of X workgroups across), one invocation per parameter, and adds the tile's sum to row y
// of the partial gradients (written, not added, in the first wave: ps.accumulate = 0). Each tensor k has a descriptor desc[k] (gpu::nn::GradDesc):
//   partial[y, offset + i * cols + j] += sum_{r < per_sample} sum_{b < n}
//       tape[b, d0 + r * dstep + i + (i >= gap_at ? gap : 0)] * (cols == 0 ? 1 : tape[b, x0 + r * xstep + j])
// (per_sample: the window's steps for a GRU tensor, 1 for a dense one; n: the tile's samples),
// summed in that order, samples b = 4c + m into four running sums by m, added pairwise at the
// end. Tape field k of local sample b is at float (y * REC + k) * TILE + b.
struct Desc {
    offset: u32, rows: u32, cols: u32, per_sample: u32,
    d0: u32, dstep: u32, gap_at: u32, gap: u32,
    x0: u32, xstep: u32, pad0: u32, pad1: u32,
}
@group(0) @binding(0) var<uniform> ps: Pass;
@group(0) @binding(1) var<uniform> desc: array<Desc, NT>;
// the tapes, read 4 samples at a time (TILE is a multiple of 4)
@group(0) @binding(2) var<storage, read> rec: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> partial: array<f32>;

@compute @workgroup_size(WG)
fn grad_partial(
    @builtin(local_invocation_index) li: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let first = (ps.first + wid.y) * TILE;
    let n = min(TILE, ps.count - first);
    for (var p = wid.x * WG + li; p < P; p += nwg.x * WG) {
        tile_grad(p, n, wid.y);
    }
}

// Parameter p of the tile in row y (n samples).
fn tile_grad(p: u32, n: u32, y: u32) {
    var k = 0u;
    for (var t = 1u; t < NT; t++) {
        if (p >= desc[t].offset) { k = t; }
    }
    let ds = desc[k];
    let e = p - ds.offset;
    let cols = max(ds.cols, 1u);
    let i = e / cols;
    let j = e % cols;
    let di = ds.d0 + i + select(0u, ds.gap, i >= ds.gap_at);
    let xj = ds.x0 + j;
    // vec4 index of tape field 0 of the row's tile; the last vec4 of a short tile is masked
    let base = y * REC * (TILE / 4u);
    let n4 = n / 4u;
    let rest = n % 4u;
    let mask = vec4<f32>(vec4<u32>(0u, 1u, 2u, 3u) < vec4<u32>(rest));
    var acc = vec4<f32>(0.0);
    for (var r = 0u; r < ds.per_sample; r++) {
        let db = base + (di + r * ds.dstep) * (TILE / 4u);
        if (ds.cols == 0u) {
            for (var b = 0u; b < n4; b++) { acc += rec[db + b]; }
            if (rest > 0u) { acc += rec[db + n4] * mask; }
        } else {
            let xb = base + (xj + r * ds.xstep) * (TILE / 4u);
            for (var b = 0u; b < n4; b++) { acc += rec[db + b] * rec[xb + b]; }
            if (rest > 0u) { acc += rec[db + n4] * rec[xb + n4] * mask; }
        }
    }
    let sum = (acc.x + acc.y) + (acc.z + acc.w);
    let o = y * P + p;
    if (ps.accumulate != 0u) {
        partial[o] = partial[o] + sum;
    } else {
        partial[o] = sum;
    }
}
