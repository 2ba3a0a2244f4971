#define_import_path bevy_path_tracer::maths

// Numerics shared with the CPU (`maths.rs`, which defines each of them too): luminance and the
// octahedral normal codec of the vertex buffer. π and the orthonormal basis around a normal are
// Bevy's (`bevy_render::maths::{PI, orthonormalize}`).

/// Rec. 709 luminance of linear RGB.
fn luminance(c: vec3<f32>) -> f32 {
    return dot(c, vec3(0.2126, 0.7152, 0.0722));
}

/// WGSL gives no guarantee that `x != x` survives optimisation, so test the exponent bits.
fn is_finite_vec3(v: vec3<f32>) -> bool {
    let bits = bitcast<vec3<u32>>(v) & vec3(0x7fffffffu);
    return all(bits < vec3(0x7f800000u));
}

/// A unit vector as two snorm16 values (Cigolle et al., "A Survey of Efficient Representations
/// for Independent Unit Vectors", JCGT 2014), as `maths::encode_octahedral` packs it.
fn encode_octahedral(n: vec3<f32>) -> u32 {
    var p = n.xy / (abs(n.x) + abs(n.y) + abs(n.z));
    if n.z < 0.0 {
        p = (1.0 - abs(p.yx)) * select(vec2(-1.0), vec2(1.0), p >= vec2(0.0));
    }
    return pack2x16snorm(p);
}

/// The inverse of `encode_octahedral`.
fn decode_octahedral(packed: u32) -> vec3<f32> {
    let e = unpack2x16snorm(packed);
    var n = vec3(e, 1.0 - abs(e.x) - abs(e.y));
    if n.z < 0.0 {
        let s = select(vec2(-1.0), vec2(1.0), n.xy >= vec2(0.0));
        n = vec3((1.0 - abs(n.yx)) * s, n.z);
    }
    return normalize(n);
}
