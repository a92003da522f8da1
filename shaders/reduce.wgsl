// Gradient of every parameter, summed over the chunk's records in a fixed order (no atomics;
// the chunks are added in chunk order: accumulate = 0 for the first). One invocation per
// parameter. Each tensor k has a descriptor desc[k] (gpu::nn::GradDesc):
//   grad[offset + i * cols + j] = sum_b sum_{r < rows_per_sample}
//       rec[b, d0 + r * dstep + i + (i >= gap_at ? gap : 0)] * (cols == 0 ? 1 : rec[b, x0 + r * xstep + j])
// where rec[b, k] = rec[k * stride + b] (field-major, see train.wgsl).
struct Desc {
    offset: u32, rows: u32, cols: u32, per_sample: u32,
    d0: u32, dstep: u32, gap_at: u32, gap: u32,
    x0: u32, xstep: u32, pad0: u32, pad1: u32,
}
@group(0) @binding(0) var<uniform> chunk: Chunk;
@group(0) @binding(1) var<storage, read> desc: array<Desc>;
@group(0) @binding(2) var<storage, read> rec: array<f32>;
@group(0) @binding(3) var<storage, read_write> grad: array<f32>;

@compute @workgroup_size(WG)
fn reduce(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let p = linear_id(gid, nwg);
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
    // eight interleaved partial sums (sample b goes to partial b % 8), added pairwise at the end:
    // more accurate than one running sum over the whole chunk, and independent chains
    var a0 = 0.0; var a1 = 0.0; var a2 = 0.0; var a3 = 0.0;
    var a4 = 0.0; var a5 = 0.0; var a6 = 0.0; var a7 = 0.0;
    let n8 = chunk.count / 8u * 8u;
    let bias = ds.cols == 0u;
    for (var r = 0u; r < ds.per_sample; r++) {
        let db = (di + r * ds.dstep) * cs;
        let xb = (xj + r * ds.xstep) * cs;
        for (var b = 0u; b < n8; b += 8u) {
            if (bias) {
                a0 += rec[db + b]; a1 += rec[db + b + 1u]; a2 += rec[db + b + 2u]; a3 += rec[db + b + 3u];
                a4 += rec[db + b + 4u]; a5 += rec[db + b + 5u]; a6 += rec[db + b + 6u]; a7 += rec[db + b + 7u];
            } else {
                a0 += rec[db + b] * rec[xb + b];
                a1 += rec[db + b + 1u] * rec[xb + b + 1u];
                a2 += rec[db + b + 2u] * rec[xb + b + 2u];
                a3 += rec[db + b + 3u] * rec[xb + b + 3u];
                a4 += rec[db + b + 4u] * rec[xb + b + 4u];
                a5 += rec[db + b + 5u] * rec[xb + b + 5u];
                a6 += rec[db + b + 6u] * rec[xb + b + 6u];
                a7 += rec[db + b + 7u] * rec[xb + b + 7u];
            }
        }
        for (var b = n8; b < chunk.count; b++) {
            var v = rec[db + b];
            if (!bias) { v *= rec[xb + b]; }
            switch (b - n8) {
                case 0u: { a0 += v; }
                case 1u: { a1 += v; }
                case 2u: { a2 += v; }
                case 3u: { a3 += v; }
                case 4u: { a4 += v; }
                case 5u: { a5 += v; }
                default: { a6 += v; }
            }
        }
    }
    var acc = ((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7));
    if (chunk.accumulate != 0u) { acc = grad[p] + acc; }
    grad[p] = acc;
}
