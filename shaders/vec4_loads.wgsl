// Prelude of kernels that read their main input `src: array<vec4<f32>>` four
// consecutive floats at a time. CPU drivers (llvmpipe) pay per storage-buffer load,
// not per float, so one vec4 load feeds four pixels; a misaligned run of four is
// assembled from the two aligned vec4s it straddles.

// Elements e .. e+3.
fn load_run(e: u32) -> vec4<f32> {
    let lo = src[e / 4u];
    let s = e % 4u;
    if (s == 0u) {
        return lo;
    }
    let hi = src[e / 4u + 1u];
    switch s {
        case 1u: { return vec4<f32>(lo.yzw, hi.x); }
        case 2u: { return vec4<f32>(lo.zw, hi.xy); }
        default: { return vec4<f32>(lo.w, hi.xyz); }
    }
}

// Elements e, e+2, e+4, e+6 (stride-2 convolutions).
fn load_run_stride2(e: u32) -> vec4<f32> {
    let a = src[e / 4u];
    let b = src[e / 4u + 1u];
    switch e % 4u {
        case 0u: { return vec4<f32>(a.xz, b.xz); }
        case 1u: { return vec4<f32>(a.yw, b.yw); }
        case 2u: {
            let c = src[e / 4u + 2u];
            return vec4<f32>(a.z, b.x, b.z, c.x);
        }
        default: {
            let c = src[e / 4u + 2u];
            return vec4<f32>(a.w, b.y, b.w, c.y);
        }
    }
}

// Element e alone.
fn load_one(e: u32) -> f32 {
    let v = src[e / 4u];
    switch e % 4u {
        case 0u: { return v.x; }
        case 1u: { return v.y; }
        case 2u: { return v.z; }
        default: { return v.w; }
    }
}
