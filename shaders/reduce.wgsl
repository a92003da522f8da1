// Gradient of every parameter, summed over the chunk's records in a fixed order (no atomics;
// the chunks are added in chunk order: accumulate = 0 for the first). One invocation per
// parameter. Each tensor k has a descriptor desc[k] (gpu::nn::GradDesc):
//   grad[offset + i * cols + j] = sum_b sum_{r < rows_per_sample}
//       rec[b, d0 + r * dstep + i + (i >= gap_at ? gap : 0)] * (cols == 0 ? 1 : rec[b, x0 + r * xstep + j])
// where rec[b, k] = rec[k * stride + b] (field-major, see train.wgsl).
struct Chunk { count: u32, offset: u32, accumulate: u32, stride: u32 }
struct Desc {
    offset: u32, rows: u32, cols: u32, per_sample: u32,
    d0: u32, dstep: u32, gap_at: u32, gap: u32,
    x0: u32, xstep: u32, pad0: u32, pad1: u32,
}
@group(0) @binding(0) var<uniform> chunk: Chunk;
@group(0) @binding(1) var<storage, read> desc: array<Desc>;
@group(0) @binding(2) var<storage, read> rec: array<f32>;
@group(0) @binding(3) var<storage, read_write> grad: array<f32>;

@compute @workgroup_size(64)
fn reduce(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let p = gid.x + gid.y * nwg.x * 64u;
    if (p >= P) { return; }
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
    let cs = chunk.stride;
    var acc = 0.0;
    if (ds.cols == 0u) {
        for (var r = 0u; r < ds.per_sample; r++) {
            let d_base = (di + r * ds.dstep) * cs;
            for (var b = 0u; b < chunk.count; b++) { acc += rec[d_base + b]; }
        }
    } else {
        for (var r = 0u; r < ds.per_sample; r++) {
            let d_base = (di + r * ds.dstep) * cs;
            let x_base = (xj + r * ds.xstep) * cs;
            for (var b = 0u; b < chunk.count; b++) {
                acc += rec[d_base + b] * rec[x_base + b];
            }
        }
    }
    if (chunk.accumulate != 0u) { acc = grad[p] + acc; }
    grad[p] = acc;
}
