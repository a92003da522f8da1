// The gradient of each tile of samples of one wave (see train.wgsl) from their tapes, added to
// the tile's row y of the partial gradients (written, not added, in the first wave:
// ps.accumulate = 0). Workgroup (x, y) takes WG consecutive blocks of tile ps.first + y (and every
// X-th group of blocks after, for a grid of X workgroups across), one invocation per block of
// BLOCK_ROWS = 8 rows x 4 columns of one tensor (a bias: 8 rows), so that each delta read serves
// 4 products and each input 8 (on lavapipe the texel fetches bound this kernel: 8 rows took
// about 15% less time than 4). Each tensor k has a descriptor desc[k] (gpu::nn::GradDesc); its
// blocks are tile0 .. tile0 + ceil(rows / 8) * tcols - 1 and
//   partial[y, offset + i * cols + j] += sum_{r < per_sample} sum_{b < n}
//       tape[b, d0 + r * dstep + i + (i >= gap_at ? gap : 0)] * (cols == 0 ? 1 : tape[b, x0 + r * xstep + j])
// (per_sample: the window's steps for a GRU tensor, 1 for a dense one; n: the tile's samples),
// summed in that order, samples b = 4c + m into four running sums by m, added pairwise at the
// end. Tape field k of local sample b is at float (y * REC + k) * TILE + b. The slots of a short
// last tile past its n samples hold invocations past the batch, whose deltas are all 0
// (train.wgsl): they are read with the last vec4 of samples and add nothing, so no mask.
struct Desc {
    offset: u32, rows: u32, cols: u32, per_sample: u32,
    d0: u32, dstep: u32, gap_at: u32, gap: u32,
    x0: u32, xstep: u32, tile0: u32, tcols: u32,
}
@group(0) @binding(0) var<uniform> ps: Pass;
@group(0) @binding(1) var<uniform> desc: array<Desc, NT>;
// binding 2: the tapes, read 4 samples at a time by tape4 (TILE is a multiple of 4), declared
// by nn_tape_storage.wgsl or nn_tape_texture.wgsl
@group(0) @binding(3) var<storage, read_write> partial: array<f32>;

@compute @workgroup_size(WG)
fn grad_partial(
    @builtin(local_invocation_index) li: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let first = (ps.first + wid.y) * TILE;
    let n = min(TILE, ps.count - first);
    for (var q = wid.x * WG + li; q < BLOCKS; q += nwg.x * WG) {
        block_grad(q, n, wid.y);
    }
}

fn hsum(v: vec4<f32>) -> f32 {
    return (v.x + v.y) + (v.z + v.w);
}

const_assert BLOCK_ROWS == 8u && BLOCK_COLS == 4u;

// Block q of the tile in row y (n samples).
fn block_grad(q: u32, n: u32, y: u32) {
    var k = 0u;
    for (var t = 1u; t < NT; t++) {
        if (q >= desc[t].tile0) { k = t; }
    }
    let ds = desc[k];
    let e = q - ds.tile0;
    let i0 = (e / ds.tcols) * BLOCK_ROWS;
    let j0 = (e % ds.tcols) * BLOCK_COLS;
    let bias = ds.cols == 0u;
    // the rows' delta fields (a row past the tensor reads some field of the tape, unused)
    let di0 = ds.d0 + i0 + 0u + select(0u, ds.gap, i0 + 0u >= ds.gap_at);
    let di1 = ds.d0 + i0 + 1u + select(0u, ds.gap, i0 + 1u >= ds.gap_at);
    let di2 = ds.d0 + i0 + 2u + select(0u, ds.gap, i0 + 2u >= ds.gap_at);
    let di3 = ds.d0 + i0 + 3u + select(0u, ds.gap, i0 + 3u >= ds.gap_at);
    let di4 = ds.d0 + i0 + 4u + select(0u, ds.gap, i0 + 4u >= ds.gap_at);
    let di5 = ds.d0 + i0 + 5u + select(0u, ds.gap, i0 + 5u >= ds.gap_at);
    let di6 = ds.d0 + i0 + 6u + select(0u, ds.gap, i0 + 6u >= ds.gap_at);
    let di7 = ds.d0 + i0 + 7u + select(0u, ds.gap, i0 + 7u >= ds.gap_at);
    let xj = ds.x0 + j0;
    // vec4 index of tape field 0 of the row's tile; vec4s of samples in the tile
    let t4 = TILE / 4u;
    let base = y * REC * t4;
    let n4 = (n + 3u) / 4u;
    // a{row}_{column}: running sums over 4 samples each (one per lane of the vec4)
    var a0_0 = vec4<f32>(0.0); var a0_1 = vec4<f32>(0.0); var a0_2 = vec4<f32>(0.0); var a0_3 = vec4<f32>(0.0);
    var a1_0 = vec4<f32>(0.0); var a1_1 = vec4<f32>(0.0); var a1_2 = vec4<f32>(0.0); var a1_3 = vec4<f32>(0.0);
    var a2_0 = vec4<f32>(0.0); var a2_1 = vec4<f32>(0.0); var a2_2 = vec4<f32>(0.0); var a2_3 = vec4<f32>(0.0);
    var a3_0 = vec4<f32>(0.0); var a3_1 = vec4<f32>(0.0); var a3_2 = vec4<f32>(0.0); var a3_3 = vec4<f32>(0.0);
    var a4_0 = vec4<f32>(0.0); var a4_1 = vec4<f32>(0.0); var a4_2 = vec4<f32>(0.0); var a4_3 = vec4<f32>(0.0);
    var a5_0 = vec4<f32>(0.0); var a5_1 = vec4<f32>(0.0); var a5_2 = vec4<f32>(0.0); var a5_3 = vec4<f32>(0.0);
    var a6_0 = vec4<f32>(0.0); var a6_1 = vec4<f32>(0.0); var a6_2 = vec4<f32>(0.0); var a6_3 = vec4<f32>(0.0);
    var a7_0 = vec4<f32>(0.0); var a7_1 = vec4<f32>(0.0); var a7_2 = vec4<f32>(0.0); var a7_3 = vec4<f32>(0.0);
    for (var r = 0u; r < ds.per_sample; r++) {
        let d0b = base + (di0 + r * ds.dstep) * t4;
        let d1b = base + (di1 + r * ds.dstep) * t4;
        let d2b = base + (di2 + r * ds.dstep) * t4;
        let d3b = base + (di3 + r * ds.dstep) * t4;
        let d4b = base + (di4 + r * ds.dstep) * t4;
        let d5b = base + (di5 + r * ds.dstep) * t4;
        let d6b = base + (di6 + r * ds.dstep) * t4;
        let d7b = base + (di7 + r * ds.dstep) * t4;
        let xb = base + (xj + r * ds.xstep) * t4;
        for (var b = 0u; b < n4; b++) {
            let d0 = tape4(d0b + b);
            let d1 = tape4(d1b + b);
            let d2 = tape4(d2b + b);
            let d3 = tape4(d3b + b);
            let d4 = tape4(d4b + b);
            let d5 = tape4(d5b + b);
            let d6 = tape4(d6b + b);
            let d7 = tape4(d7b + b);
            if (bias) {
                a0_0 += d0;
                a1_0 += d1;
                a2_0 += d2;
                a3_0 += d3;
                a4_0 += d4;
                a5_0 += d5;
                a6_0 += d6;
                a7_0 += d7;
            } else {
                let x0 = tape4(xb + 0u * t4 + b);
                let x1 = tape4(xb + 1u * t4 + b);
                let x2 = tape4(xb + 2u * t4 + b);
                let x3 = tape4(xb + 3u * t4 + b);
                a0_0 += d0 * x0; a0_1 += d0 * x1; a0_2 += d0 * x2; a0_3 += d0 * x3;
                a1_0 += d1 * x0; a1_1 += d1 * x1; a1_2 += d1 * x2; a1_3 += d1 * x3;
                a2_0 += d2 * x0; a2_1 += d2 * x1; a2_2 += d2 * x2; a2_3 += d2 * x3;
                a3_0 += d3 * x0; a3_1 += d3 * x1; a3_2 += d3 * x2; a3_3 += d3 * x3;
                a4_0 += d4 * x0; a4_1 += d4 * x1; a4_2 += d4 * x2; a4_3 += d4 * x3;
                a5_0 += d5 * x0; a5_1 += d5 * x1; a5_2 += d5 * x2; a5_3 += d5 * x3;
                a6_0 += d6 * x0; a6_1 += d6 * x1; a6_2 += d6 * x2; a6_3 += d6 * x3;
                a7_0 += d7 * x0; a7_1 += d7 * x1; a7_2 += d7 * x2; a7_3 += d7 * x3;
            }
        }
    }
    let cols = max(ds.cols, 1u);
    var sums: array<array<f32, 4>, 8>;
    sums[0] = array<f32, 4>(hsum(a0_0), hsum(a0_1), hsum(a0_2), hsum(a0_3));
    sums[1] = array<f32, 4>(hsum(a1_0), hsum(a1_1), hsum(a1_2), hsum(a1_3));
    sums[2] = array<f32, 4>(hsum(a2_0), hsum(a2_1), hsum(a2_2), hsum(a2_3));
    sums[3] = array<f32, 4>(hsum(a3_0), hsum(a3_1), hsum(a3_2), hsum(a3_3));
    sums[4] = array<f32, 4>(hsum(a4_0), hsum(a4_1), hsum(a4_2), hsum(a4_3));
    sums[5] = array<f32, 4>(hsum(a5_0), hsum(a5_1), hsum(a5_2), hsum(a5_3));
    sums[6] = array<f32, 4>(hsum(a6_0), hsum(a6_1), hsum(a6_2), hsum(a6_3));
    sums[7] = array<f32, 4>(hsum(a7_0), hsum(a7_1), hsum(a7_2), hsum(a7_3));
    for (var ii = 0u; ii < BLOCK_ROWS; ii++) {
        let i = i0 + ii;
        if (i >= ds.rows) { break; }
        for (var jj = 0u; jj < BLOCK_COLS; jj++) {
            let j = j0 + jj;
            if (j >= cols) { break; }
            let o = y * P + ds.offset + i * cols + j;
            let v = sums[ii][jj];
            if (ps.accumulate != 0u) {
                partial[o] = partial[o] + v;
            } else {
                partial[o] = v;
            }
        }
    }
}
