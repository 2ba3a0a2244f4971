//! Image error metrics shared by the benchmarks that compare against references.

use bevy::math::{UVec2, Vec3};

/// relMSE: the mean over pixels and channels of (I − R)² / (R² + 0.01).
pub fn rel_mse(image: &[Vec3], reference: &[Vec3]) -> f64 {
    let mut sum = 0.0;
    for (i, r) in image.iter().zip(reference) {
        for c in 0..3 {
            let (i, r) = (i[c] as f64, r[c] as f64);
            sum += (i - r).powi(2) / (r * r + 0.01);
        }
    }
    sum / (3 * reference.len()) as f64
}

/// The image as FLIP and PNGs see it: times `exposure`, Reinhard, sRGB, 8 bits, RGB triples.
pub fn tonemapped(image: &[Vec3], exposure: f32) -> Vec<u8> {
    let encode = |x: f32| {
        let x = (x * exposure).max(0.0);
        let x = x / (1.0 + x);
        let s = if x <= 0.0031308 {
            12.92 * x
        } else {
            1.055 * x.powf(1.0 / 2.4) - 0.055
        };
        (s * 255.0).round().clamp(0.0, 255.0) as u8
    };
    image
        .iter()
        .flat_map(|c| [encode(c.x), encode(c.y), encode(c.z)])
        .collect()
}

/// Mean FLIP (Andersson et al. 2020, NVIDIA's reference implementation) of two tonemapped
/// images of `size` pixels, at its default viewing distance.
pub fn flip_ldr(image: &[u8], reference: &[u8], size: UVec2) -> f64 {
    let map = nv_flip::flip(
        nv_flip::FlipImageRgb8::with_data(size.x, size.y, reference),
        nv_flip::FlipImageRgb8::with_data(size.x, size.y, image),
        nv_flip::DEFAULT_PIXELS_PER_DEGREE,
    );
    nv_flip::FlipPool::from_image(&map).mean() as f64
}
