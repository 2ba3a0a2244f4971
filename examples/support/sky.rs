//! The procedural sky the outdoor demos share.

use bevy::asset::RenderAssetUsages;
use bevy::prelude::*;
use bevy::render::render_resource::{Extent3d, TextureDimension, TextureFormat};

/// Luminance of the sky at the zenith and the horizon, in nits (a clear day).
pub const ZENITH: f32 = 4000.0;
pub const HORIZON: f32 = 9000.0;

/// An equirectangular sky: blue at the zenith, paler and brighter towards the horizon, and a
/// dim ground colour below it (hidden by a ground plane, but seen by downward rays past it).
pub fn sky_image() -> Image {
    let (w, h) = (256u32, 128u32);
    let mut data = Vec::with_capacity((w * h * 16) as usize);
    for y in 0..h {
        let elevation = 0.5 - (y as f32 + 0.5) / h as f32; // +0.5 at the zenith
        for _ in 0..w {
            let c = if elevation >= 0.0 {
                let t = (1.0 - 2.0 * elevation).powi(3); // 1 at the horizon
                let zenith = Vec3::new(0.25, 0.45, 1.0) * ZENITH;
                let horizon = Vec3::new(0.85, 0.9, 1.0) * HORIZON;
                zenith.lerp(horizon, t)
            } else {
                Vec3::new(0.3, 0.27, 0.22) * 1500.0
            };
            for v in [c.x, c.y, c.z, 1.0] {
                data.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
    Image::new(
        Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
        TextureDimension::D2,
        data,
        TextureFormat::Rgba32Float,
        RenderAssetUsages::default(),
    )
}
