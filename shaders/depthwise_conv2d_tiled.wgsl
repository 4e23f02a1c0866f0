// The gpu tier's depthwise 2-D convolution (groups == Cin == Cout) with fused epilogue.
// A workgroup of 128 threads computes a tile of 64 output columns x `tile_rows` (8, 4
// or 2) output rows of one channel (workgroup z). The tile's input footprint,
// `tile_h` x `tile_w`, is staged once in workgroup memory through the padding, each
// lane loading the next column, so that each input value is read from memory once
// where the shared kernel reads it once per tap. Thread `lane` owns column `lane % 64`
// and `tile_rows / 2` consecutive rows (accumulated as one vec4; rows past them are
// computed and dropped), so the 64 lanes of a row store 64 consecutive pixels. The
// reduction runs in the shared kernel's order (kernel row, kernel column) with padded
// taps reading zero: the two tiers give the same bits.

@group(0) @binding(1) var<storage, read> src: array<f32>;

const TILE_COLS: u32 = 64u;
// 8 KiB, the gpu tier's workgroup-memory floor (`Tier::Gpu`); src/kernels/conv2d/depthwise.rs
// picks `tile_rows` so that the footprint fits.
const TILE_ELEMS: u32 = 2048u;

var<workgroup> tile: array<f32, TILE_ELEMS>;

@compute @workgroup_size(128)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lane: u32) {
    let c = wg.z;
    let ox0 = wg.x * TILE_COLS;
    let oy0 = wg.y * p.tile_rows;
    let iy0 = i32(oy0 * p.win.stride_h) - p.win.pad_h;
    let ix0 = i32(ox0 * p.win.stride_w) - p.win.pad_w;
    let plane = p.in_base + c * p.in_plane;
    for (var e = lane; e < p.tile_h * p.tile_w; e += 128u) {
        let ty = e / p.tile_w;
        let iy = pad_index(iy0 + i32(ty), i32(p.in_h), p.win.mode_h);
        let ix = pad_index(ix0 + i32(e - ty * p.tile_w), i32(p.in_w), p.win.mode_w);
        var v = 0.0;
        if (iy >= 0 && ix >= 0) {
            v = src[plane + u32(iy) * p.in_w + u32(ix)];
        }
        tile[e] = v;
    }
    workgroupBarrier();

    let col = lane % TILE_COLS;
    let rows_each = p.tile_rows / 2u;
    let row0 = lane / TILE_COLS * rows_each;
    // Footprint index of this thread's first row's tap (0, 0), and the step to the next row.
    let first = row0 * p.win.stride_h * p.tile_w + col * p.win.stride_w;
    let row_step = p.win.stride_h * p.tile_w;
    let last = TILE_ELEMS - 1u;
    var acc = vec4<f32>(0.0);
    var wi = (p.ch_base + c) * p.win.k_h * p.win.k_w;
    for (var ky = 0u; ky < p.win.k_h; ky++) {
        for (var kx = 0u; kx < p.win.k_w; kx++) {
            let t = first + ky * p.tile_w + kx;
            let x = vec4<f32>(
                tile[min(t, last)],
                tile[min(t + row_step, last)],
                tile[min(t + 2u * row_step, last)],
                tile[min(t + 3u * row_step, last)],
            );
            acc = fma(x, vec4<f32>(weights[wi]), acc);
            wi += 1u;
        }
    }

    let ox = ox0 + col;
    if (ox >= p.out_w) {
        return;
    }
    let bias = channel_bias(c);
    let alpha = channel_alpha(c);
    for (var i = 0u; i < rows_each; i++) {
        let oy = oy0 + row0 + i;
        if (oy >= p.out_h) {
            break;
        }
        finish_output(c * p.out_plane + oy * p.out_w + ox, acc[i], bias, alpha);
    }
}
