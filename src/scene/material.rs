//! `StandardMaterial` → `GpuMaterial`. The tracer reads Bevy's material directly; there is no
//! material type of its own.

use crate::gpu_types::GpuMaterial;
use bevy::prelude::*;

/// The subset of `StandardMaterial` the tracer shades with, in linear RGB.
///
/// `base_color` is the Lambert albedo. `emissive` is radiance in Bevy's units (nits), the same
/// value Bevy's raster adds to the lit colour; unlike raster with the default
/// `emissive_exposure_weight` of 0, the path tracer always applies the camera's exposure to it,
/// since emitted light must also light the scene in the same units as everything else.
pub fn gpu_material(material: &StandardMaterial) -> GpuMaterial {
    let base = material.base_color.to_linear();
    let emissive = material.emissive;
    let finite = |v: f32| if v.is_finite() { v.max(0.0) } else { 0.0 };
    GpuMaterial {
        base_color: [
            finite(base.red).min(1.0),
            finite(base.green).min(1.0),
            finite(base.blue).min(1.0),
            finite(base.alpha).min(1.0),
        ],
        emissive: [
            finite(emissive.red),
            finite(emissive.green),
            finite(emissive.blue),
            0.0,
        ],
    }
}

/// The fields of `material` that hold something the tracer does not model yet, by name, so the
/// user can be told once instead of seeing them silently dropped.
pub fn ignored_fields(material: &StandardMaterial) -> Vec<&'static str> {
    let defaults = StandardMaterial::default();
    let mut out = Vec::new();
    let mut check = |name: &'static str, ignored: bool| {
        if ignored {
            out.push(name);
        }
    };
    check("base_color_texture", material.base_color_texture.is_some());
    check("emissive_texture", material.emissive_texture.is_some());
    check("normal_map_texture", material.normal_map_texture.is_some());
    check(
        "metallic_roughness_texture",
        material.metallic_roughness_texture.is_some(),
    );
    check("metallic", material.metallic != 0.0);
    check(
        "specular_transmission",
        material.specular_transmission != 0.0,
    );
    check("diffuse_transmission", material.diffuse_transmission != 0.0);
    check("alpha_mode", material.alpha_mode != AlphaMode::Opaque);
    check("unlit", material.unlit);
    check("clearcoat", material.clearcoat != defaults.clearcoat);
    check(
        "anisotropy_strength",
        material.anisotropy_strength != defaults.anisotropy_strength,
    );
    out
}

/// The images a material samples, so that their changes can restart accumulation.
pub fn material_images(material: &StandardMaterial) -> impl Iterator<Item = AssetId<Image>> + '_ {
    [
        &material.base_color_texture,
        &material.emissive_texture,
        &material.normal_map_texture,
        &material.metallic_roughness_texture,
        &material.occlusion_texture,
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
            ..default()
        };
        let g = gpu_material(&m);
        // sRGB 0.5 is linear 0.214.
        assert!((g.base_color[0] - 0.21404).abs() < 1e-4);
        assert_eq!(g.base_color[2], 1.0);
        assert_eq!(g.emissive[..3], [0.0, 0.0, 7.0]);
    }

    #[test]
    fn names_what_it_ignores() {
        assert!(ignored_fields(&StandardMaterial::default()).is_empty());
        let m = StandardMaterial {
            metallic: 1.0,
            unlit: true,
            ..default()
        };
        assert_eq!(ignored_fields(&m), vec!["metallic", "unlit"]);
    }
}
