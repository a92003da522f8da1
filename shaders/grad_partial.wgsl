// The gradient of each row of tiles of one wave (see train.wgsl) from their tapes, added to
// the partial gradients' row y (written, not added, in the first wave: ps.accumulate = 0). Row y
// sums tiles y * ROW_TILES .. (y + 1) * ROW_TILES - 1 of the wave (so that a row sums 64 samples
// whatever the tile: smaller tiles suit the per-sample kernels, a row per small tile made this
// kernel and grad_sum slower). Workgroup (x, y) takes WG consecutive blocks of row y (and every
// X-th group of blocks after, for a grid of X workgroups across), one invocation per block of
// BLOCK_ROWS = 8 rows x BLOCK_COLS = 8 columns of one tensor (a bias: 8 rows), so that each
// delta read serves 8 products and each input 8 (on lavapipe the texel fetches bound this
// kernel; paper net at B = 4096, one lavapipe thread: 8 x 4 with vec4 sums 31.3 ms, with scalar
// sums 29.3, 8 x 8 24.3; 8 x 4 had taken 15% less time than 4 x 4). Each tensor k has a
// descriptor desc[k] (gpu::nn::GradDesc); its blocks are
// tile0 .. tile0 + ceil(rows / 8) * tcols - 1, and
//   partial[y, offset + i * cols + j] += sum_{tiles} sum_{r < per_sample} sum_{b < n}
//       tape[b, d0 + r * dstep + i + (i >= gap_at ? gap : 0)] * (cols == 0 ? 1 : tape[b, x0 + r * xstep + j])
// (per_sample: the window's steps for a GRU tensor, 1 for a dense one; n: a tile's samples),
// summed in that order, each vec4 of samples b = 4c .. 4c + 3 as a dot product (or, for a bias,
// a pairwise sum) added to one running sum. Tape field k of local sample b of the wave's tile yt
// is at float (yt * REC + k) * TILE + b. The slots of a short last tile past its n samples hold
// invocations past the batch, whose deltas are all 0 (train.wgsl): they are read with the last
// vec4 of samples and add nothing, so no mask.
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
    for (var q = wid.x * WG + li; q < BLOCKS; q += nwg.x * WG) {
        block_grad(q, wid.y);
    }
}

fn hsum(v: vec4<f32>) -> f32 {
    return (v.x + v.y) + (v.z + v.w);
}

const_assert BLOCK_ROWS == 8u && BLOCK_COLS == 8u;

// Block q of partial row y: tiles y * ROW_TILES .. of the wave, as many as it has.
fn block_grad(q: u32, y: u32) {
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
    // vec4s of samples in a tile
    let t4 = TILE / 4u;
    // a{row}_{column}: the running sums, scalars (a vec4 of sums is four vectors on lavapipe, and
    // a block's vectors live on the stack)
    var a0_0 = 0.0; var a0_1 = 0.0; var a0_2 = 0.0; var a0_3 = 0.0; var a0_4 = 0.0; var a0_5 = 0.0; var a0_6 = 0.0; var a0_7 = 0.0;
    var a1_0 = 0.0; var a1_1 = 0.0; var a1_2 = 0.0; var a1_3 = 0.0; var a1_4 = 0.0; var a1_5 = 0.0; var a1_6 = 0.0; var a1_7 = 0.0;
    var a2_0 = 0.0; var a2_1 = 0.0; var a2_2 = 0.0; var a2_3 = 0.0; var a2_4 = 0.0; var a2_5 = 0.0; var a2_6 = 0.0; var a2_7 = 0.0;
    var a3_0 = 0.0; var a3_1 = 0.0; var a3_2 = 0.0; var a3_3 = 0.0; var a3_4 = 0.0; var a3_5 = 0.0; var a3_6 = 0.0; var a3_7 = 0.0;
    var a4_0 = 0.0; var a4_1 = 0.0; var a4_2 = 0.0; var a4_3 = 0.0; var a4_4 = 0.0; var a4_5 = 0.0; var a4_6 = 0.0; var a4_7 = 0.0;
    var a5_0 = 0.0; var a5_1 = 0.0; var a5_2 = 0.0; var a5_3 = 0.0; var a5_4 = 0.0; var a5_5 = 0.0; var a5_6 = 0.0; var a5_7 = 0.0;
    var a6_0 = 0.0; var a6_1 = 0.0; var a6_2 = 0.0; var a6_3 = 0.0; var a6_4 = 0.0; var a6_5 = 0.0; var a6_6 = 0.0; var a6_7 = 0.0;
    var a7_0 = 0.0; var a7_1 = 0.0; var a7_2 = 0.0; var a7_3 = 0.0; var a7_4 = 0.0; var a7_5 = 0.0; var a7_6 = 0.0; var a7_7 = 0.0;
    // the row's tiles, one after the other
    for (var yt = y * ROW_TILES; yt < min((y + 1u) * ROW_TILES, ps.rows); yt++) {
        // vec4 index of tape field 0 of the tile; its vec4s of samples
        let base = yt * REC * t4;
        let n4 = (min(TILE, ps.count - (ps.first + yt) * TILE) + 3u) / 4u;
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
                    a0_0 += hsum(d0);
                    a1_0 += hsum(d1);
                    a2_0 += hsum(d2);
                    a3_0 += hsum(d3);
                    a4_0 += hsum(d4);
                    a5_0 += hsum(d5);
                    a6_0 += hsum(d6);
                    a7_0 += hsum(d7);
                } else {
                    let x0 = tape4(xb + 0u * t4 + b);
                    let x1 = tape4(xb + 1u * t4 + b);
                    let x2 = tape4(xb + 2u * t4 + b);
                    let x3 = tape4(xb + 3u * t4 + b);
                    let x4 = tape4(xb + 4u * t4 + b);
                    let x5 = tape4(xb + 5u * t4 + b);
                    let x6 = tape4(xb + 6u * t4 + b);
                    let x7 = tape4(xb + 7u * t4 + b);
                    a0_0 += dot(d0, x0); a0_1 += dot(d0, x1); a0_2 += dot(d0, x2); a0_3 += dot(d0, x3); a0_4 += dot(d0, x4); a0_5 += dot(d0, x5); a0_6 += dot(d0, x6); a0_7 += dot(d0, x7);
                    a1_0 += dot(d1, x0); a1_1 += dot(d1, x1); a1_2 += dot(d1, x2); a1_3 += dot(d1, x3); a1_4 += dot(d1, x4); a1_5 += dot(d1, x5); a1_6 += dot(d1, x6); a1_7 += dot(d1, x7);
                    a2_0 += dot(d2, x0); a2_1 += dot(d2, x1); a2_2 += dot(d2, x2); a2_3 += dot(d2, x3); a2_4 += dot(d2, x4); a2_5 += dot(d2, x5); a2_6 += dot(d2, x6); a2_7 += dot(d2, x7);
                    a3_0 += dot(d3, x0); a3_1 += dot(d3, x1); a3_2 += dot(d3, x2); a3_3 += dot(d3, x3); a3_4 += dot(d3, x4); a3_5 += dot(d3, x5); a3_6 += dot(d3, x6); a3_7 += dot(d3, x7);
                    a4_0 += dot(d4, x0); a4_1 += dot(d4, x1); a4_2 += dot(d4, x2); a4_3 += dot(d4, x3); a4_4 += dot(d4, x4); a4_5 += dot(d4, x5); a4_6 += dot(d4, x6); a4_7 += dot(d4, x7);
                    a5_0 += dot(d5, x0); a5_1 += dot(d5, x1); a5_2 += dot(d5, x2); a5_3 += dot(d5, x3); a5_4 += dot(d5, x4); a5_5 += dot(d5, x5); a5_6 += dot(d5, x6); a5_7 += dot(d5, x7);
                    a6_0 += dot(d6, x0); a6_1 += dot(d6, x1); a6_2 += dot(d6, x2); a6_3 += dot(d6, x3); a6_4 += dot(d6, x4); a6_5 += dot(d6, x5); a6_6 += dot(d6, x6); a6_7 += dot(d6, x7);
                    a7_0 += dot(d7, x0); a7_1 += dot(d7, x1); a7_2 += dot(d7, x2); a7_3 += dot(d7, x3); a7_4 += dot(d7, x4); a7_5 += dot(d7, x5); a7_6 += dot(d7, x6); a7_7 += dot(d7, x7);
                }
            }
        }
    }
    let cols = max(ds.cols, 1u);
    var sums: array<array<f32, 8>, 8>;
    sums[0] = array<f32, 8>(a0_0, a0_1, a0_2, a0_3, a0_4, a0_5, a0_6, a0_7);
    sums[1] = array<f32, 8>(a1_0, a1_1, a1_2, a1_3, a1_4, a1_5, a1_6, a1_7);
    sums[2] = array<f32, 8>(a2_0, a2_1, a2_2, a2_3, a2_4, a2_5, a2_6, a2_7);
    sums[3] = array<f32, 8>(a3_0, a3_1, a3_2, a3_3, a3_4, a3_5, a3_6, a3_7);
    sums[4] = array<f32, 8>(a4_0, a4_1, a4_2, a4_3, a4_4, a4_5, a4_6, a4_7);
    sums[5] = array<f32, 8>(a5_0, a5_1, a5_2, a5_3, a5_4, a5_5, a5_6, a5_7);
    sums[6] = array<f32, 8>(a6_0, a6_1, a6_2, a6_3, a6_4, a6_5, a6_6, a6_7);
    sums[7] = array<f32, 8>(a7_0, a7_1, a7_2, a7_3, a7_4, a7_5, a7_6, a7_7);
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
