//! `StandardMaterial` → `GpuMaterial`. The tracer reads Bevy's material directly; there is no
//! material type of its own. docs/MATERIALS.md describes the model the shader builds from it.

use crate::gpu_types::{
    GpuMaterial, GpuTextureRef, MATERIAL_ALPHA_BLEND, MATERIAL_ALPHA_MASK, MATERIAL_CULL_BACK,
    MATERIAL_CULL_FRONT, MATERIAL_FLIP_NORMAL_Y, MATERIAL_UNLIT,
};
use bevy::mesh::UvChannel;
use bevy::prelude::*;
use bevy::render::render_resource::Face;

/// A material as extracted: its GPU form with texture slots still empty, and the images that
/// fill them once the atlas is packed (`GpuScene`), in the order base colour, emissive,
/// metallic-roughness, normal map.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct ExtractedMaterial {
    pub gpu: GpuMaterial,
    pub textures: [Option<AssetId<Image>>; 4],
}

impl ExtractedMaterial {
    /// The GPU material with each texture slot pointing into the atlas (`refs` gives an image's
    /// place; images that are not there leave the slot empty, which reads as white).
    pub(crate) fn resolve(
        &self,
        refs: impl Fn(AssetId<Image>) -> Option<GpuTextureRef>,
    ) -> GpuMaterial {
        let mut m = self.gpu;
        let slot = |i: usize| self.textures[i].and_then(&refs).unwrap_or_default();
        m.base_color_texture = slot(0);
        m.emissive_texture = slot(1);
        m.metallic_roughness_texture = slot(2);
        m.normal_map_texture = slot(3);
        m
    }
}

fn finite_or(v: f32, fallback: f32) -> f32 {
    if v.is_finite() { v } else { fallback }
}

/// Converts `material`, clamping every factor into its valid range; non-finite values become
/// Bevy's defaults. Emissive is radiance in Bevy's units (nits); unlike raster with the default
/// `emissive_exposure_weight` of 0, the path tracer always applies the camera's exposure to it,
/// since emitted light must light the scene in the same units as everything else.
pub(crate) fn extract_material(material: &StandardMaterial) -> ExtractedMaterial {
    let defaults = StandardMaterial::default();
    let unit = |v: f32, d: f32| finite_or(v, d).clamp(0.0, 1.0);
    let base = material.base_color.to_linear();
    let emissive = material.emissive;
    let tint = material.specular_tint.to_linear();
    let reflectance = unit(material.reflectance, defaults.reflectance);
    let f0 = |c: f32| {
        let r = unit(c, 1.0) * reflectance;
        0.16 * r * r
    };

    // glTF's KHR_materials_volume: σ = −ln(attenuation_color) / attenuation_distance.
    let attenuation = material.attenuation_color.to_linear();
    let distance = finite_or(material.attenuation_distance, f32::INFINITY);
    let absorption = |c: f32| {
        if distance == f32::INFINITY || distance <= 0.0 {
            0.0
        } else {
            -(unit(c, 1.0).max(1e-6)).ln() / distance
        }
    };

    let mut flags = 0;
    let mut alpha_cutoff = 0.5;
    match material.alpha_mode {
        AlphaMode::Opaque => {}
        AlphaMode::Mask(cutoff) => {
            flags |= MATERIAL_ALPHA_MASK;
            alpha_cutoff = unit(cutoff, 0.5);
        }
        AlphaMode::Blend
        | AlphaMode::Premultiplied
        | AlphaMode::AlphaToCoverage
        | AlphaMode::Add
        | AlphaMode::Multiply => flags |= MATERIAL_ALPHA_BLEND,
    }
    if material.unlit {
        flags |= MATERIAL_UNLIT;
    }
    match material.cull_mode {
        Some(Face::Back) => flags |= MATERIAL_CULL_BACK,
        Some(Face::Front) => flags |= MATERIAL_CULL_FRONT,
        None => {}
    }
    if material.flip_normal_map_y {
        flags |= MATERIAL_FLIP_NORMAL_Y;
    }
    let uv = material.uv_transform;
    let uv_finite = uv.is_finite();
    let (x_axis, y_axis, offset) = if uv_finite {
        (uv.matrix2.x_axis, uv.matrix2.y_axis, uv.translation)
    } else {
        (Vec2::X, Vec2::Y, Vec2::ZERO)
    };
    let ior = finite_or(material.ior, defaults.ior);
    ExtractedMaterial {
        gpu: GpuMaterial {
            base_color: [
                unit(base.red, 1.0),
                unit(base.green, 1.0),
                unit(base.blue, 1.0),
                unit(base.alpha, 1.0),
            ],
            emissive: [emissive.red, emissive.green, emissive.blue]
                .map(|v| finite_or(v, 0.0).max(0.0)),
            flags,
            f0_dielectric: [f0(tint.red), f0(tint.green), f0(tint.blue)],
            perceptual_roughness: unit(
                material.perceptual_roughness,
                defaults.perceptual_roughness,
            ),
            absorption: [
                absorption(attenuation.red),
                absorption(attenuation.green),
                absorption(attenuation.blue),
            ],
            metallic: unit(material.metallic, 0.0),
            specular_transmission: unit(material.specular_transmission, 0.0),
            diffuse_transmission: unit(material.diffuse_transmission, 0.0),
            ior: if ior > 0.0 { ior } else { defaults.ior },
            alpha_cutoff,
            uv_transform: [x_axis.x, x_axis.y, y_axis.x, y_axis.y],
            uv_offset: offset.to_array(),
            thickness: finite_or(material.thickness, 0.0).max(0.0),
            ..default()
        },
        textures: [
            material.base_color_texture.as_ref().map(|h| h.id()),
            material.emissive_texture.as_ref().map(|h| h.id()),
            material.metallic_roughness_texture.as_ref().map(|h| h.id()),
            material.normal_map_texture.as_ref().map(|h| h.id()),
        ],
    }
}

/// What the tracer does not model in `material`, by field name, so the user can be told once
/// instead of seeing it silently dropped. Values that are out of range or not finite are named
/// too, since extraction clamps or replaces them.
pub(crate) fn ignored_fields(material: &StandardMaterial) -> Vec<&'static str> {
    let defaults = StandardMaterial::default();
    let mut out = Vec::new();
    let mut check = |name: &'static str, ignored: bool| {
        if ignored {
            out.push(name);
        }
    };
    check("clearcoat", material.clearcoat != defaults.clearcoat);
    check(
        "anisotropy_strength",
        material.anisotropy_strength != defaults.anisotropy_strength,
    );
    check("depth_map (parallax)", material.depth_map.is_some());
    check(
        "alpha_mode (Add and Multiply are traced as Blend)",
        matches!(material.alpha_mode, AlphaMode::Add | AlphaMode::Multiply),
    );
    let uv1 = |channel: &UvChannel, texture: &Option<Handle<Image>>| {
        texture.is_some() && *channel == UvChannel::Uv1
    };
    check(
        "UvChannel::Uv1 (textures read UV_0)",
        uv1(&material.base_color_channel, &material.base_color_texture)
            || uv1(&material.emissive_channel, &material.emissive_texture)
            || uv1(
                &material.metallic_roughness_channel,
                &material.metallic_roughness_texture,
            )
            || uv1(&material.normal_map_channel, &material.normal_map_texture),
    );
    let invalid = |v: f32, lo: f32, hi: f32| !v.is_finite() || v < lo || v > hi;
    check(
        "perceptual_roughness (outside [0, 1])",
        invalid(material.perceptual_roughness, 0.0, 1.0),
    );
    check(
        "metallic (outside [0, 1])",
        invalid(material.metallic, 0.0, 1.0),
    );
    check(
        "reflectance (outside [0, 1])",
        invalid(material.reflectance, 0.0, 1.0),
    );
    check(
        "specular_transmission (outside [0, 1])",
        invalid(material.specular_transmission, 0.0, 1.0),
    );
    check(
        "diffuse_transmission (outside [0, 1])",
        invalid(material.diffuse_transmission, 0.0, 1.0),
    );
    check(
        "ior (not positive)",
        invalid(material.ior, f32::MIN_POSITIVE, f32::MAX),
    );
    check(
        "uv_transform (not finite)",
        !material.uv_transform.is_finite(),
    );
    let unit_colour = |c: Color| {
        let c = c.to_linear();
        [c.red, c.green, c.blue, c.alpha]
            .iter()
            .any(|&v| invalid(v, 0.0, 1.0))
    };
    check(
        "base_color (a channel outside [0, 1])",
        unit_colour(material.base_color),
    );
    check(
        "specular_tint (a channel outside [0, 1])",
        unit_colour(material.specular_tint),
    );
    check(
        "attenuation_color (a channel outside [0, 1])",
        unit_colour(material.attenuation_color),
    );
    let e = material.emissive;
    check(
        "emissive (negative or not finite)",
        [e.red, e.green, e.blue]
            .iter()
            .any(|&v| invalid(v, 0.0, f32::MAX)),
    );
    check(
        "thickness (negative or not finite)",
        invalid(material.thickness, 0.0, f32::MAX),
    );
    check(
        "attenuation_distance (not positive)",
        material.attenuation_distance.is_nan() || material.attenuation_distance <= 0.0,
    );
    check(
        "alpha_mode (Mask cutoff outside [0, 1])",
        matches!(material.alpha_mode, AlphaMode::Mask(c) if invalid(c, 0.0, 1.0)),
    );
    out
}

/// The images a material samples, so that their changes can restart accumulation.
pub(crate) fn material_images(
    material: &StandardMaterial,
) -> impl Iterator<Item = AssetId<Image>> + '_ {
    [
        &material.base_color_texture,
        &material.emissive_texture,
        &material.normal_map_texture,
        &material.metallic_roughness_texture,
    ]
    .into_iter()
    .flatten()
    .map(|h| h.id())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colours_are_linear_and_sanitised() {
        let m = StandardMaterial {
            base_color: Color::srgb(0.5, 0.0, 2.0),
            emissive: LinearRgba::rgb(f32::NAN, -1.0, 7.0),
            perceptual_roughness: f32::NAN,
            ior: -2.0,
            ..default()
        };
        let g = extract_material(&m).gpu;
        // sRGB 0.5 is linear 0.214.
        assert!((g.base_color[0] - 0.21404).abs() < 1e-4);
        assert_eq!(g.base_color[2], 1.0);
        assert_eq!(g.emissive, [0.0, 0.0, 7.0]);
        assert_eq!(g.perceptual_roughness, 0.5);
        assert_eq!(g.ior, 1.5);
        // Bevy's default reflectance 0.5 is 4 %.
        assert!((g.f0_dielectric[1] - 0.04).abs() < 1e-6);
        assert_eq!(g.flags, MATERIAL_CULL_BACK);
    }

    #[test]
    fn volume_absorption_follows_khr_materials_volume() {
        let m = StandardMaterial {
            attenuation_color: Color::linear_rgb(0.5, 1.0, 0.25),
            attenuation_distance: 2.0,
            ..default()
        };
        let a = extract_material(&m).gpu.absorption;
        // exp(−σ d) at d = attenuation_distance gives back attenuation_color.
        assert!(((-a[0] * 2.0).exp() - 0.5).abs() < 1e-6);
        assert_eq!(a[1], 0.0);
        assert!(((-a[2] * 2.0).exp() - 0.25).abs() < 1e-6);
        assert_eq!(
            extract_material(&StandardMaterial::default())
                .gpu
                .absorption,
            [0.0; 3]
        );
    }

    #[test]
    fn names_what_it_ignores() {
        assert!(ignored_fields(&StandardMaterial::default()).is_empty());
        let m = StandardMaterial {
            clearcoat: 1.0,
            metallic: 2.0,
            ..default()
        };
        assert_eq!(
            ignored_fields(&m),
            vec!["clearcoat", "metallic (outside [0, 1])"]
        );
        // Values that extraction replaces are named too.
        let m = StandardMaterial {
            base_color: Color::linear_rgb(2.0, 0.5, 0.5),
            emissive: LinearRgba::rgb(f32::NAN, 1.0, 1.0),
            thickness: -1.0,
            attenuation_distance: 0.0,
            alpha_mode: AlphaMode::Mask(f32::NAN),
            ..default()
        };
        assert_eq!(
            ignored_fields(&m),
            vec![
                "base_color (a channel outside [0, 1])",
                "emissive (negative or not finite)",
                "thickness (negative or not finite)",
                "attenuation_distance (not positive)",
                "alpha_mode (Mask cutoff outside [0, 1])",
            ]
        );
    }
}
