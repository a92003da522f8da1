// The gradient of each tile of samples of one wave (see train.wgsl) from their tapes, added to
// the tile's row y of the partial gradients (written, not added, in the first wave:
// ps.accumulate = 0). Workgroup (x, y) takes WG consecutive blocks of tile ps.first + y (and every
// X-th group of blocks after, for a grid of X workgroups across), one invocation per block of
// 4 rows x 4 columns of one tensor (a bias: 4 rows), so that each tape value read serves 4
// products. Each tensor k has a descriptor desc[k] (gpu::nn::GradDesc); its blocks are
// tile0 .. tile0 + ceil(rows / 4) * tcols - 1 and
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

// Block q of the tile in row y (n samples).
fn block_grad(q: u32, n: u32, y: u32) {
    var k = 0u;
    for (var t = 1u; t < NT; t++) {
        if (q >= desc[t].tile0) { k = t; }
    }
    let ds = desc[k];
    let e = q - ds.tile0;
    let i0 = (e / ds.tcols) * 4u;
    let j0 = (e % ds.tcols) * 4u;
    let bias = ds.cols == 0u;
    // the four rows' delta fields (a row past the tensor reads some field of the tape, unused)
    let di0 = ds.d0 + i0 + 0u + select(0u, ds.gap, i0 + 0u >= ds.gap_at);
    let di1 = ds.d0 + i0 + 1u + select(0u, ds.gap, i0 + 1u >= ds.gap_at);
    let di2 = ds.d0 + i0 + 2u + select(0u, ds.gap, i0 + 2u >= ds.gap_at);
    let di3 = ds.d0 + i0 + 3u + select(0u, ds.gap, i0 + 3u >= ds.gap_at);
    let xj = ds.x0 + j0;
    // vec4 index of tape field 0 of the row's tile; vec4s of samples in the tile
    let t4 = TILE / 4u;
    let base = y * REC * t4;
    let n4 = (n + 3u) / 4u;
    var a00 = vec4<f32>(0.0); var a01 = vec4<f32>(0.0); var a02 = vec4<f32>(0.0); var a03 = vec4<f32>(0.0);
    var a10 = vec4<f32>(0.0); var a11 = vec4<f32>(0.0); var a12 = vec4<f32>(0.0); var a13 = vec4<f32>(0.0);
    var a20 = vec4<f32>(0.0); var a21 = vec4<f32>(0.0); var a22 = vec4<f32>(0.0); var a23 = vec4<f32>(0.0);
    var a30 = vec4<f32>(0.0); var a31 = vec4<f32>(0.0); var a32 = vec4<f32>(0.0); var a33 = vec4<f32>(0.0);
    for (var r = 0u; r < ds.per_sample; r++) {
        let d0b = base + (di0 + r * ds.dstep) * t4;
        let d1b = base + (di1 + r * ds.dstep) * t4;
        let d2b = base + (di2 + r * ds.dstep) * t4;
        let d3b = base + (di3 + r * ds.dstep) * t4;
        let xb = base + (xj + r * ds.xstep) * t4;
        for (var b = 0u; b < n4; b++) {
            let d0 = tape4(d0b + b);
            let d1 = tape4(d1b + b);
            let d2 = tape4(d2b + b);
            let d3 = tape4(d3b + b);
            if (bias) {
                a00 += d0;
                a10 += d1;
                a20 += d2;
                a30 += d3;
            } else {
                let x0 = tape4(xb + b);
                let x1 = tape4(xb + t4 + b);
                let x2 = tape4(xb + 2u * t4 + b);
                let x3 = tape4(xb + 3u * t4 + b);
                a00 += d0 * x0; a01 += d0 * x1; a02 += d0 * x2; a03 += d0 * x3;
                a10 += d1 * x0; a11 += d1 * x1; a12 += d1 * x2; a13 += d1 * x3;
                a20 += d2 * x0; a21 += d2 * x1; a22 += d2 * x2; a23 += d2 * x3;
                a30 += d3 * x0; a31 += d3 * x1; a32 += d3 * x2; a33 += d3 * x3;
            }
        }
    }
    let cols = max(ds.cols, 1u);
    let sums = array<vec4<f32>, 4>(
        vec4<f32>(hsum(a00), hsum(a01), hsum(a02), hsum(a03)),
        vec4<f32>(hsum(a10), hsum(a11), hsum(a12), hsum(a13)),
        vec4<f32>(hsum(a20), hsum(a21), hsum(a22), hsum(a23)),
        vec4<f32>(hsum(a30), hsum(a31), hsum(a32), hsum(a33)),
    );
    for (var ii = 0u; ii < 4u; ii++) {
        let i = i0 + ii;
        if (i >= ds.rows) { break; }
        for (var jj = 0u; jj < 4u; jj++) {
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
