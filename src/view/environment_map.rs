//! An environment image decoded for tracing: an equirectangular HDR image, or a Bevy cubemap
//! converted to one, or a uniform colour, with the tables that importance sample it by
//! luminance through a piecewise-constant 2D distribution (pbrt-v4's `PiecewiseConstant2D`
//! idea: a marginal CDF over rows and a conditional CDF per row), so that next-event estimation
//! finds a small bright sun in an environment as readily as an area light.

use crate::gpu_types::GpuEnvironment;
use bevy::prelude::*;
use bevy::render::render_resource::TextureFormat;
use std::f32::consts::PI;

/// An environment ready for the GPU: linear radiance per texel and the sampling tables.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct EnvironmentMap {
    pub size: UVec2,
    /// Row-major linear RGBA radiance (times intensity), `size.x * size.y` texels.
    pub radiance: Vec<[f32; 4]>,
    /// `cdf_width × (size.y + 1)` values: entry i of row j < size.y is the normalised CDF of
    /// row j through texel i (so the last is 1); row size.y holds the marginal CDF over rows the
    /// same way. Unused entries are 1. Leaving out the leading 0 keeps the width within the
    /// texture limit whenever the image itself is.
    pub cdf: Vec<f32>,
    pub cdf_width: u32,
    /// Σ luminance · sin θ over texels: turns a texel's weight into its probability. 0 when the
    /// environment is black, which turns its sampling off.
    pub total: f32,
}

fn luminance(c: [f32; 4]) -> f32 {
    crate::maths::luminance(Vec3::new(c[0], c[1], c[2]))
}

impl EnvironmentMap {
    /// A uniform environment of one radiance.
    pub(crate) fn uniform(radiance: Vec3) -> Self {
        Self::from_texels(UVec2::ONE, vec![radiance.extend(1.0).to_array()])
    }

    /// Reads an equirectangular image; `None` (with the reason) if its format is unreadable.
    pub(crate) fn from_image(image: &Image, intensity: f32) -> Result<Self, String> {
        let (w, h) = (image.width(), image.height());
        if w == 0 || h == 0 {
            return Err("it is empty".into());
        }
        let mut texels = Vec::with_capacity((w * h) as usize);
        for y in 0..h {
            for x in 0..w {
                let c = image
                    .get_color_at(x, y)
                    .map_err(|e| {
                        format!(
                            "its format {:?} cannot be read: {e}",
                            image.texture_descriptor.format
                        )
                    })?
                    .to_linear();
                let v = Vec3::new(c.red, c.green, c.blue) * intensity;
                let v = if v.is_finite() {
                    v.max(Vec3::ZERO)
                } else {
                    Vec3::ZERO
                };
                texels.push(v.extend(1.0).to_array());
            }
        }
        Ok(Self::from_texels(UVec2::new(w, h), texels))
    }

    /// Reads a cubemap (Bevy's `Skybox` or `EnvironmentMapLight` image: six layers, mip 0 used)
    /// into an equirectangular map of four texels per face texel of width, looking the cube
    /// up as Bevy's raster does: cubemaps are left-handed, so z is negated.
    pub(crate) fn from_cubemap(image: &Image, intensity: f32) -> Result<Self, String> {
        let desc = &image.texture_descriptor;
        let face = UVec2::new(desc.size.width, desc.size.height);
        if desc.size.depth_or_array_layers != 6 || face.x == 0 || face.x != face.y {
            return Err(format!(
                "it is not a cubemap of six square layers ({}×{}×{})",
                face.x, face.y, desc.size.depth_or_array_layers
            ));
        }
        let data = image
            .data
            .as_deref()
            .ok_or("its pixels are not on the CPU")?;
        let format = desc.format;
        let texel_bytes = format
            .block_copy_size(None)
            .filter(|_| format.block_dimensions() == (1, 1))
            .ok_or_else(|| format!("its format {format:?} is compressed"))?
            as usize;
        let face_bytes = (face.x * face.y) as usize * texel_bytes;
        // Layer-major data holds every mip of a layer before the next layer.
        let layer_stride = match image.data_order {
            bevy::render::render_resource::TextureDataOrder::MipMajor => face_bytes,
            _ => (0..desc.mip_level_count)
                .map(|m| ((face.x >> m).max(1) * (face.y >> m).max(1)) as usize * texel_bytes)
                .sum(),
        };
        if data.len() < 5 * layer_stride + face_bytes {
            return Err("its data is shorter than six faces".into());
        }
        let decode = |bytes: &[u8]| -> Result<Vec3, String> { decode_texel(format, bytes) };
        // About as many texels as the cube has, capped to keep the tables small.
        let width = (4 * face.x).clamp(16, 2048);
        let size = UVec2::new(width, width / 2);
        let mut texels = Vec::with_capacity((size.x * size.y) as usize);
        for y in 0..size.y {
            for x in 0..size.x {
                let uv = Vec2::new(
                    (x as f32 + 0.5) / size.x as f32,
                    (y as f32 + 0.5) / size.y as f32,
                );
                let d = uv_to_direction(uv);
                let (layer, st) = cube_face(Vec3::new(d.x, d.y, -d.z));
                let tx = ((st.x * face.x as f32) as u32).min(face.x - 1);
                let ty = ((st.y * face.y as f32) as u32).min(face.y - 1);
                let offset = layer * layer_stride + (ty * face.x + tx) as usize * texel_bytes;
                let v = decode(&data[offset..offset + texel_bytes])? * intensity;
                let v = if v.is_finite() {
                    v.max(Vec3::ZERO)
                } else {
                    Vec3::ZERO
                };
                texels.push(v.extend(1.0).to_array());
            }
        }
        Ok(Self::from_texels(size, texels))
    }

    fn from_texels(size: UVec2, radiance: Vec<[f32; 4]>) -> Self {
        let (w, h) = (size.x as usize, size.y as usize);
        let cdf_width = w.max(h) as u32;
        let mut cdf = vec![1.0f32; cdf_width as usize * (h + 1)];
        let mut row_sums = Vec::with_capacity(h);
        for j in 0..h {
            // Texel rows cover equal angles; sin θ at the row centre is their solid-angle weight.
            let sin_theta = (PI * (j as f32 + 0.5) / h as f32).sin();
            let row = &mut cdf[j * cdf_width as usize..][..w];
            let mut acc = 0.0f64;
            let mut running = Vec::with_capacity(w);
            for i in 0..w {
                acc += (luminance(radiance[j * w + i]) * sin_theta) as f64;
                running.push(acc);
            }
            for i in 0..w {
                row[i] = if acc > 0.0 {
                    (running[i] / acc) as f32
                } else {
                    (i + 1) as f32 / w as f32
                };
            }
            row[w - 1] = 1.0;
            row_sums.push(acc);
        }
        let total: f64 = row_sums.iter().sum();
        let marginal = &mut cdf[h * cdf_width as usize..][..h];
        let mut acc = 0.0f64;
        for j in 0..h {
            acc += row_sums[j];
            marginal[j] = if total > 0.0 {
                (acc / total) as f32
            } else {
                (j + 1) as f32 / h as f32
            };
        }
        marginal[h - 1] = 1.0;
        Self {
            size,
            radiance,
            cdf,
            cdf_width,
            total: total as f32,
        }
    }

    /// Whether the radiance and CDF textures fit a GPU whose 2D textures are at most
    /// `max_texture` texels a side. The CDF texture is a row taller than the image (its
    /// marginal row), so an image exactly `max_texture` tall does not fit.
    pub(crate) fn fits_texture_limit(&self, max_texture: u32) -> bool {
        self.size.x <= max_texture && self.size.y < max_texture && self.cdf_width <= max_texture
    }

    /// The uniform block the shader reads alongside the two textures.
    pub(crate) fn gpu(&self, rotation: Quat) -> GpuEnvironment {
        GpuEnvironment {
            env_from_world: Mat4::from_quat(rotation.inverse()).to_cols_array_2d(),
            size: self.size.to_array(),
            total: self.total,
            cdf_width: self.cdf_width,
        }
    }

    #[cfg(test)]
    /// Solid-angle density with which the shader's `sample_environment` picks direction `d`
    /// (environment space): P(texel) · W·H / (2π² sin θ).
    pub(crate) fn pdf(&self, d: Vec3) -> f32 {
        if self.total <= 0.0 {
            return 0.0;
        }
        let (uv, sin_theta) = direction_to_uv(d);
        let (w, h) = (self.size.x as f32, self.size.y as f32);
        let i = ((uv.x * w) as u32).min(self.size.x - 1);
        let j = ((uv.y * h) as u32).min(self.size.y - 1);
        let row_sin = (PI * (j as f32 + 0.5) / h).sin();
        let p = luminance(self.radiance[(j * self.size.x + i) as usize]) * row_sin / self.total;
        if sin_theta <= 0.0 {
            0.0
        } else {
            p * w * h / (2.0 * PI * PI * sin_theta)
        }
    }
}

/// The cube face and (s, t) a direction looks up, per the Vulkan specification's cube map face
/// selection (layers +x, −x, +y, −y, +z, −z).
fn cube_face(c: Vec3) -> (usize, Vec2) {
    let a = c.abs();
    let (layer, sc, tc, ma) = if a.x >= a.y && a.x >= a.z {
        if c.x > 0.0 {
            (0, -c.z, -c.y, a.x)
        } else {
            (1, c.z, -c.y, a.x)
        }
    } else if a.y >= a.z {
        if c.y > 0.0 {
            (2, c.x, c.z, a.y)
        } else {
            (3, c.x, -c.z, a.y)
        }
    } else if c.z > 0.0 {
        (4, c.x, -c.y, a.z)
    } else {
        (5, -c.x, -c.y, a.z)
    };
    (
        layer,
        Vec2::new(0.5 * (sc / ma + 1.0), 0.5 * (tc / ma + 1.0)),
    )
}

fn half_to_f32(h: u16) -> f32 {
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exponent = ((h >> 10) & 0x1f) as i32;
    let mantissa = (h & 0x3ff) as f32;
    match exponent {
        0 => sign * mantissa * 2f32.powi(-24),
        31 => {
            if mantissa == 0.0 {
                sign * f32::INFINITY
            } else {
                f32::NAN
            }
        }
        e => sign * (1.0 + mantissa / 1024.0) * 2f32.powi(e - 15),
    }
}

/// One texel of the uncompressed formats Bevy's environment maps come in, as linear RGB.
fn decode_texel(format: TextureFormat, b: &[u8]) -> Result<Vec3, String> {
    let f32_at =
        |i: usize| f32::from_le_bytes([b[4 * i], b[4 * i + 1], b[4 * i + 2], b[4 * i + 3]]);
    let f16_at = |i: usize| half_to_f32(u16::from_le_bytes([b[2 * i], b[2 * i + 1]]));
    let srgb = |v: u8| Color::srgb_u8(v, v, v).to_linear().red;
    Ok(match format {
        TextureFormat::Rgba32Float => Vec3::new(f32_at(0), f32_at(1), f32_at(2)),
        TextureFormat::Rgba16Float => Vec3::new(f16_at(0), f16_at(1), f16_at(2)),
        TextureFormat::Rgb9e5Ufloat => {
            // Shared-exponent RGB: three 9-bit mantissas, a 5-bit exponent biased by 15.
            let v = u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            let scale = 2f32.powi((v >> 27) as i32 - 15 - 9);
            Vec3::new(
                (v & 0x1ff) as f32,
                ((v >> 9) & 0x1ff) as f32,
                ((v >> 18) & 0x1ff) as f32,
            ) * scale
        }
        TextureFormat::Rgba8UnormSrgb => Vec3::new(srgb(b[0]), srgb(b[1]), srgb(b[2])),
        TextureFormat::Rgba8Unorm => Vec3::new(b[0] as f32, b[1] as f32, b[2] as f32) / 255.0,
        other => {
            return Err(format!(
                "its format {other:?} is not read by the path tracer"
            ));
        }
    })
}

#[cfg(test)]
/// The equirectangular mapping shared with `environment.wgsl`: u = ½ + atan2(x, −z) / 2π,
/// v = acos(y) / π. Returns (u, v) and sin θ.
pub(crate) fn direction_to_uv(d: Vec3) -> (Vec2, f32) {
    let d = d.normalize();
    let u = 0.5 + d.x.atan2(-d.z) / (2.0 * PI);
    let v = d.y.clamp(-1.0, 1.0).acos() / PI;
    (
        Vec2::new(u.rem_euclid(1.0), v),
        (1.0 - d.y * d.y).max(0.0).sqrt(),
    )
}

/// The inverse of [`direction_to_uv`].
pub(crate) fn uv_to_direction(uv: Vec2) -> Vec3 {
    let phi = (uv.x - 0.5) * 2.0 * PI;
    let theta = uv.y * PI;
    Vec3::new(
        theta.sin() * phi.sin(),
        theta.cos(),
        -theta.sin() * phi.cos(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn texel_formats_decode() {
        assert_eq!(half_to_f32(0x3c00), 1.0);
        assert_eq!(half_to_f32(0xc000), -2.0);
        // 9e5: mantissa 256 with exponent 15 + 9 − 8 is 1.0.
        let one = 256u32 | (256 << 9) | (256 << 18) | (16 << 27);
        assert_eq!(
            decode_texel(TextureFormat::Rgb9e5Ufloat, &one.to_le_bytes()).unwrap(),
            Vec3::ONE
        );
        assert!(decode_texel(TextureFormat::Bc6hRgbUfloat, &[0; 16]).is_err());
    }

    #[test]
    fn cube_faces_follow_the_vulkan_table() {
        assert_eq!(cube_face(Vec3::X).0, 0);
        assert_eq!(cube_face(Vec3::NEG_Y).0, 3);
        let (layer, st) = cube_face(Vec3::new(0.5, 0.2, 1.0));
        assert_eq!(layer, 4);
        assert!((st - Vec2::new(0.75, 0.4)).length() < 1e-6);
    }

    #[test]
    fn mapping_round_trips_and_faces_minus_z_at_the_centre() {
        assert!((uv_to_direction(Vec2::new(0.5, 0.5)) - Vec3::NEG_Z).length() < 1e-6);
        assert!((uv_to_direction(Vec2::new(0.3, 0.0)) - Vec3::Y).length() < 1e-6);
        for k in 0..100 {
            let uv = Vec2::new(
                (k as f32 * 0.137 + 0.01) % 1.0,
                (k as f32 * 0.071 + 0.02) % 0.98 + 0.01,
            );
            let (back, _) = direction_to_uv(uv_to_direction(uv));
            assert!((back - uv).length() < 1e-4, "{uv} → {back}");
        }
    }

    /// An image at the texture limit fits unless it is that tall, since its CDF needs a row
    /// more; the CDF, which leaves out the leading 0, is never wider than the image.
    #[test]
    fn texture_limit_counts_the_cdf_row() {
        let map = |w: u32, h: u32| {
            EnvironmentMap::from_texels(
                UVec2::new(w, h),
                vec![[1.0, 1.0, 1.0, 1.0]; (w * h) as usize],
            )
        };
        assert!(map(8, 3).fits_texture_limit(8));
        assert_eq!(map(8, 3).cdf_width, 8);
        assert!(!map(9, 3).fits_texture_limit(8));
        assert!(map(4, 7).fits_texture_limit(8));
        assert!(!map(4, 8).fits_texture_limit(8));
    }

    /// The tables are a probability distribution over the sphere: the solid-angle pdf
    /// integrates to 1, and a black environment turns sampling off.
    #[test]
    fn pdf_integrates_to_one_over_the_sphere() {
        let (w, h) = (16u32, 8u32);
        let texels: Vec<[f32; 4]> = (0..w * h)
            .map(|i| [1.0 + (i % 7) as f32, 0.5, (i % 3) as f32, 1.0])
            .collect();
        let env = EnvironmentMap::from_texels(UVec2::new(w, h), texels);
        let n = 400;
        let mut integral = 0.0f64;
        for a in 0..n {
            for b in 0..n {
                // Midpoint rule in (u, v), dω = 2π² sin θ du dv.
                let uv = Vec2::new((a as f32 + 0.5) / n as f32, (b as f32 + 0.5) / n as f32);
                let d = uv_to_direction(uv);
                let sin_theta = (uv.y * PI).sin();
                integral += (env.pdf(d) * 2.0 * PI * PI * sin_theta) as f64 / (n * n) as f64;
            }
        }
        assert!((integral - 1.0).abs() < 1e-3, "∫pdf = {integral}");
        assert_eq!(EnvironmentMap::uniform(Vec3::ZERO).total, 0.0);
        let marginal = &env.cdf[h as usize * env.cdf_width as usize..][..h as usize];
        assert!(marginal.windows(2).all(|p| p[0] <= p[1]));
        assert_eq!(marginal[h as usize - 1], 1.0);
    }
}
