#define_import_path bevy_path_tracer::textures

#import bevy_path_tracer::scene_bindings::{Material, TextureRef, texture_atlas, TEXTURE_PRESENT, TEXTURE_ADDRESS_U_SHIFT, TEXTURE_ADDRESS_V_SHIFT, ADDRESS_REPEAT, ADDRESS_MIRROR, TEXTURE_NEAREST, TEXTURE_SRGB}

// Textures live in sub-rectangles of an atlas, so the sampler's work is done here: address modes
// per texture, bilinear or nearest filtering, and sRGB decoding before filtering. There are no
// mip levels: a progressive tracer jitters every pixel, so accumulation box-filters the texture
// over the pixel's footprint by itself.

/// The texel index `i` of an axis of `n` texels under address mode `mode` (wgpu's semantics).
fn address(i: i32, n: i32, mode: u32) -> i32 {
    if mode == ADDRESS_REPEAT {
        return ((i % n) + n) % n;
    }
    if mode == ADDRESS_MIRROR {
        let period = 2 * n;
        let k = ((i % period) + period) % period;
        return select(period - 1 - k, k, k < n);
    }
    return clamp(i, 0, n - 1);
}

/// The sRGB transfer function's inverse (IEC 61966-2-1).
fn srgb_to_linear(c: vec3<f32>) -> vec3<f32> {
    let low = c / 12.92;
    let high = pow((c + 0.055) / 1.055, vec3(2.4));
    return select(high, low, c <= vec3(0.04045));
}

fn load_texel(t: TextureRef, size: vec2<i32>, texel: vec2<i32>) -> vec4<f32> {
    let mode_u = (t.flags >> TEXTURE_ADDRESS_U_SHIFT) & 3u;
    let mode_v = (t.flags >> TEXTURE_ADDRESS_V_SHIFT) & 3u;
    let local = vec2(address(texel.x, size.x, mode_u), address(texel.y, size.y, mode_v));
    let origin = vec2<i32>(vec2(t.offset & 0xffffu, t.offset >> 16u));
    var c = textureLoad(texture_atlas, origin + local, i32(t.layer), 0);
    if (t.flags & TEXTURE_SRGB) != 0u {
        c = vec4(srgb_to_linear(c.rgb), c.a);
    }
    return c;
}

/// The texture's linear value at `uv`; white for no texture, so that factors pass through.
/// Scenes without textures compile none of this (`TEXTURES`).
fn sample_texture(t: TextureRef, uv_in: vec2<f32>) -> vec4<f32> {
#ifdef TEXTURES
    if (t.flags & TEXTURE_PRESENT) == 0u {
        return vec4(1.0);
    }
    // A NaN UV (a broken mesh) reads texel 0 instead of undefined memory.
    let bits = bitcast<vec2<u32>>(uv_in) & vec2(0x7fffffffu);
    let uv = select(vec2(0.0), uv_in, bits < vec2(0x7f800000u));
    let size = vec2<i32>(vec2(t.size & 0xffffu, t.size >> 16u));
    // Far outside [0, 1], f32 UVs lose the fraction anyway; clamping keeps the i32 casts defined.
    let p = clamp(uv * vec2<f32>(size), vec2(-1.0e7), vec2(1.0e7));
    if (t.flags & TEXTURE_NEAREST) != 0u {
        return load_texel(t, size, vec2<i32>(floor(p)));
    }
    let q = p - 0.5;
    let base = floor(q);
    let f = q - base;
    let i = vec2<i32>(base);
    let c00 = load_texel(t, size, i);
    let c10 = load_texel(t, size, i + vec2(1, 0));
    let c01 = load_texel(t, size, i + vec2(0, 1));
    let c11 = load_texel(t, size, i + vec2(1, 1));
    return mix(mix(c00, c10, f.x), mix(c01, c11, f.x), f.y);
#else
    return vec4(1.0);
#endif
}

/// Bevy's `uv_transform` applied to a mesh UV.
fn material_uv(m: Material, uv: vec2<f32>) -> vec2<f32> {
    return mat2x2(m.uv_transform.xy, m.uv_transform.zw) * uv + m.uv_offset;
}
