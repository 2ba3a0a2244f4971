//! Numerics shared by the CPU and the shaders, each defined once here and mirrored in WGSL where
//! the GPU needs it (`shaders/maths.wgsl`): luminance, the octahedral normal and angle
//! tangent codecs of the vertex buffer, and the row layout of affine transforms.

use bevy::prelude::*;

/// Rec. 709 luminance of linear RGB, as `luminance` in `maths.wgsl` computes it: light selection,
/// the firefly clamp, exposure and error statistics all weigh colours with it.
pub fn luminance(c: Vec3) -> f32 {
    c.dot(Vec3::new(0.2126, 0.7152, 0.0722))
}

/// The first three rows of an affine transform, as the shaders store transforms
/// (`array<vec4<f32>, 3>`, applied as dot products with `vec4(p, 1)`).
pub(crate) fn affine_rows(m: Mat4) -> [[f32; 4]; 3] {
    let t = m.transpose();
    [
        t.x_axis.to_array(),
        t.y_axis.to_array(),
        t.z_axis.to_array(),
    ]
}

/// Bit 16 of an encoded tangent: present.
pub(crate) const TANGENT_PRESENT: u32 = 0x10000;
/// Bit 15 of an encoded tangent: the bitangent is −N × T.
pub(crate) const TANGENT_NEGATIVE_BITANGENT: u32 = 0x8000;

/// A tangent as its angle about the vertex's encoded normal, in the frame glam's
/// `any_orthonormal_pair` builds from the normal the shader decodes (Bevy's `orthonormalize` in
/// WGSL is the same construction, Duff et al. 2017), so that both sides agree: 15 bits of angle
/// (0.011°), the bitangent sign, and a presence bit. 0 for no usable tangent.
pub(crate) fn encode_tangent(normal: u32, tangent: Vec4) -> u32 {
    let n = decode_octahedral(normal);
    let t = tangent.truncate();
    if !t.is_finite() {
        return 0;
    }
    let t = t - n * n.dot(t);
    if t.length_squared() < 1e-12 {
        return 0;
    }
    let (x, y) = n.any_orthonormal_pair();
    let angle = t.dot(y).atan2(t.dot(x)).rem_euclid(std::f32::consts::TAU);
    let q = ((angle / std::f32::consts::TAU * 32768.0).round() as u32) % 32768;
    let sign = if tangent.w < 0.0 {
        TANGENT_NEGATIVE_BITANGENT
    } else {
        0
    };
    q | sign | TANGENT_PRESENT
}

#[cfg(test)]
/// The inverse of [`encode_tangent`], for tests.
pub(crate) fn decode_tangent(normal: u32, packed: u32) -> Option<Vec4> {
    if packed & TANGENT_PRESENT == 0 {
        return None;
    }
    let n = decode_octahedral(normal);
    let (x, y) = n.any_orthonormal_pair();
    let angle = (packed & 0x7fff) as f32 * std::f32::consts::TAU / 32768.0;
    let sign = if packed & TANGENT_NEGATIVE_BITANGENT != 0 {
        -1.0
    } else {
        1.0
    };
    Some((angle.cos() * x + angle.sin() * y).extend(sign))
}

/// Octahedral encoding of a unit vector into two snorm16 values (Cigolle et al., JCGT 2014);
/// decoded by `decode_octahedral` in `maths.wgsl`. Non-unit or non-finite input maps to +z.
pub(crate) fn encode_octahedral(n: Vec3) -> u32 {
    let n = if n.is_finite() {
        n.try_normalize().unwrap_or(Vec3::Z)
    } else {
        Vec3::Z
    };
    let l1 = n.x.abs() + n.y.abs() + n.z.abs();
    let mut e = Vec2::new(n.x, n.y) / l1;
    if n.z < 0.0 {
        let sign = Vec2::new(
            if e.x >= 0.0 { 1.0 } else { -1.0 },
            if e.y >= 0.0 { 1.0 } else { -1.0 },
        );
        e = (Vec2::ONE - Vec2::new(e.y.abs(), e.x.abs())) * sign;
    }
    let q = |x: f32| ((x.clamp(-1.0, 1.0) * 32767.0).round() as i16) as u16 as u32;
    q(e.x) | (q(e.y) << 16)
}

/// The exact inverse of [`encode_octahedral`] on the CPU, for tests and CPU references.
pub(crate) fn decode_octahedral(packed: u32) -> Vec3 {
    let d = |x: u32| ((x as u16 as i16) as f32 / 32767.0).max(-1.0);
    let e = Vec2::new(d(packed & 0xffff), d(packed >> 16));
    let mut n = Vec3::new(e.x, e.y, 1.0 - e.x.abs() - e.y.abs());
    if n.z < 0.0 {
        let sign = Vec2::new(
            if n.x >= 0.0 { 1.0 } else { -1.0 },
            if n.y >= 0.0 { 1.0 } else { -1.0 },
        );
        let xy = (Vec2::ONE - Vec2::new(n.y.abs(), n.x.abs())) * sign;
        n = Vec3::new(xy.x, xy.y, n.z);
    }
    n.normalize()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tangents_round_trip_within_a_hundredth_of_a_degree() {
        let mut state = 7u32;
        let mut next = || {
            state = state.wrapping_mul(1664525).wrapping_add(1013904223);
            (state >> 8) as f32 / (1 << 24) as f32 * 2.0 - 1.0
        };
        for _ in 0..2000 {
            let n = Vec3::new(next(), next(), next()).normalize();
            let t = n
                .any_orthonormal_vector()
                .rotate_towards(n.cross(Vec3::X), next() * 3.0);
            let t = (t - n * n.dot(t)).normalize();
            let w = if next() < 0.0 { -1.0 } else { 1.0 };
            let packed = encode_octahedral(n);
            let d = decode_tangent(packed, encode_tangent(packed, t.extend(w))).unwrap();
            let nd = decode_octahedral(packed);
            let expected = (t - nd * nd.dot(t)).normalize();
            // |a × b| = sin of the angle, precise where acos of the dot product is not.
            let error = d.truncate().cross(expected).length();
            assert!(error < 2e-4, "{t} → {d}: {error}");
            assert_eq!(d.w, w);
        }
        assert_eq!(
            encode_tangent(encode_octahedral(Vec3::Z), Vec4::new(0.0, 0.0, 1.0, 1.0)),
            0
        );
    }

    #[test]
    fn octahedral_round_trip_is_accurate_everywhere() {
        let mut worst = 0.0f32;
        for i in 0..2000 {
            // A Fibonacci sphere covers both hemispheres and the octahedron's folds.
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / 2000.0;
            let r = (1.0 - z * z).sqrt();
            let phi = i as f32 * 2.399963;
            let n = Vec3::new(r * phi.cos(), r * phi.sin(), z);
            worst = worst.max((decode_octahedral(encode_octahedral(n)) - n).length());
        }
        for n in [
            Vec3::X,
            Vec3::NEG_X,
            Vec3::Y,
            Vec3::NEG_Y,
            Vec3::Z,
            Vec3::NEG_Z,
        ] {
            worst = worst.max((decode_octahedral(encode_octahedral(n)) - n).length());
        }
        assert!(worst < 1e-4, "worst octahedral error {worst}");
        assert_eq!(decode_octahedral(encode_octahedral(Vec3::NAN)), Vec3::Z);
    }
}
