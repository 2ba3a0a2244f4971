//! Materials for the glTF: `StandardMaterial` as metallic-roughness with the extensions Bevy's
//! loader reads back, and its textures as PNG images with their samplers and UV transforms.

use super::buffers::Buffers;
use bevy::image::{ImageAddressMode, ImageFilterMode, ImageSampler, ImageSamplerDescriptor};
use bevy::platform::collections::HashMap;
use bevy::prelude::*;
use bevy::render::render_resource::TextureFormat;
use serde_json::{Value, json};

fn linear3(c: Color) -> [f32; 3] {
    let c = c.to_linear();
    [c.red, c.green, c.blue]
}

/// `m` as a glTF material named `name`: its factors and extensions, then its textures.
pub(super) fn material_json(
    m: &StandardMaterial,
    name: &str,
    textures: &mut Textures,
    buffers: &mut Buffers,
    skipped: &mut Vec<String>,
) -> Value {
    let base = m.base_color.to_linear();
    let mut out = json!({
        "name": name,
        "pbrMetallicRoughness": {
            "baseColorFactor": [base.red, base.green, base.blue, base.alpha],
            "metallicFactor": m.metallic,
            "roughnessFactor": m.perceptual_roughness,
        },
        "doubleSided": m.double_sided,
    });
    let extensions = extensions(m, name, &mut out, skipped);
    if !extensions.is_empty() {
        out["extensions"] = Value::Object(extensions);
    }
    match m.alpha_mode {
        AlphaMode::Opaque => {}
        AlphaMode::Mask(cutoff) => {
            out["alphaMode"] = json!("MASK");
            out["alphaCutoff"] = json!(cutoff);
        }
        AlphaMode::Blend | AlphaMode::Premultiplied | AlphaMode::AlphaToCoverage => {
            out["alphaMode"] = json!("BLEND")
        }
        other => skipped.push(format!("material {name:?}: alpha mode {other:?}")),
    }
    textures_json(m, name, &mut out, (textures, buffers), skipped);
    // glTF's default: back faces culled unless double-sided. Bevy reads `cull_mode` from it.
    if m.cull_mode.is_none() && !m.double_sided {
        skipped.push(format!(
            "material {name:?}: cull_mode None without double_sided (glTF culls back faces)"
        ));
    }
    out
}
/// The material's glTF extensions (emissive strength, specular, transmission, IOR, volume,
/// unlit); the emissive factor goes into `out` itself.
fn extensions(
    m: &StandardMaterial,
    name: &str,
    out: &mut Value,
    skipped: &mut Vec<String>,
) -> serde_json::Map<String, Value> {
    let mut extensions = serde_json::Map::new();
    let e = m.emissive;
    let strength = e.red.max(e.green).max(e.blue);
    if strength > 0.0 {
        // glTF caps emissiveFactor at 1: the brightest channel goes into the strength.
        out["emissiveFactor"] = json!([e.red / strength, e.green / strength, e.blue / strength]);
        if strength != 1.0 {
            extensions.insert(
                "KHR_materials_emissive_strength".into(),
                json!({ "emissiveStrength": strength }),
            );
        }
    }
    // Bevy's loader sets reflectance = 0.5 · specularFactor (KHR_materials_specular), so the
    // factor's [0, 1] covers reflectance [0, 0.5].
    let tint = linear3(m.specular_tint);
    if m.reflectance != 0.5 || tint != [1.0; 3] {
        if m.reflectance > 0.5 {
            skipped.push(format!(
                "material {name:?}: reflectance {} above 0.5 (exported as 0.5)",
                m.reflectance
            ));
        }
        extensions.insert(
            "KHR_materials_specular".into(),
            json!({ "specularFactor": (2.0 * m.reflectance).clamp(0.0, 1.0), "specularColorFactor": tint }),
        );
    }
    if m.specular_transmission > 0.0 {
        extensions.insert(
            "KHR_materials_transmission".into(),
            json!({ "transmissionFactor": m.specular_transmission }),
        );
    }
    if m.ior != 1.5 {
        extensions.insert("KHR_materials_ior".into(), json!({ "ior": m.ior }));
    }
    if m.thickness > 0.0 || m.attenuation_distance.is_finite() {
        let mut volume = json!({ "thicknessFactor": m.thickness, "attenuationColor": linear3(m.attenuation_color) });
        if m.attenuation_distance.is_finite() {
            volume["attenuationDistance"] = json!(m.attenuation_distance);
        }
        extensions.insert("KHR_materials_volume".into(), volume);
    }
    if m.unlit {
        extensions.insert("KHR_materials_unlit".into(), json!({}));
    }
    extensions
}

/// The material's textures as glTF texture references in `out`, each image written once.
fn textures_json(
    m: &StandardMaterial,
    name: &str,
    out: &mut Value,
    (textures, buffers): (&mut Textures, &mut Buffers),
    skipped: &mut Vec<String>,
) {
    // `uv_transform` only matters, and is only exported, where a texture reads it.
    let textured = [
        &m.base_color_texture,
        &m.metallic_roughness_texture,
        &m.emissive_texture,
        &m.normal_map_texture,
    ]
    .iter()
    .any(|t| t.is_some());
    let transform = textured
        .then(|| texture_transform(m.uv_transform, name, skipped))
        .flatten();
    let mut info =
        |handle: &Option<Handle<Image>>, slot: &str, srgb: bool, skipped: &mut Vec<String>| {
            let what = format!("material {name:?}: {slot}");
            let index = textures.texture(buffers, handle.as_ref()?, srgb, &what, skipped)?;
            let mut info = json!({ "index": index });
            if let Some(t) = &transform {
                info["extensions"] = json!({ "KHR_texture_transform": t });
                textures.transform_used = true;
            }
            Some(info)
        };
    if let Some(t) = info(&m.base_color_texture, "base_color_texture", true, skipped) {
        out["pbrMetallicRoughness"]["baseColorTexture"] = t;
    }
    if let Some(t) = info(
        &m.metallic_roughness_texture,
        "metallic_roughness_texture",
        false,
        skipped,
    ) {
        out["pbrMetallicRoughness"]["metallicRoughnessTexture"] = t;
    }
    if let Some(t) = info(&m.emissive_texture, "emissive_texture", true, skipped) {
        out["emissiveTexture"] = t;
        if out.get("emissiveFactor").is_none() {
            // The texture multiplies the factor, whose glTF default is black.
            skipped.push(format!(
                "material {name:?}: emissive_texture under a black emissive"
            ));
        }
    }
    if let Some(t) = info(&m.normal_map_texture, "normal_map_texture", false, skipped) {
        if m.flip_normal_map_y {
            skipped.push(format!(
                "material {name:?}: flip_normal_map_y (glTF normal maps are +Y)"
            ));
        }
        out["normalTexture"] = t;
    }
    if m.occlusion_texture.is_some() {
        skipped.push(format!(
            "material {name:?}: occlusion_texture (the tracer does not read it)"
        ));
    }
}

/// Images written so far, as glTF `images`, `textures` and `samplers`.
pub(super) struct Textures<'a> {
    assets: &'a Assets<Image>,
    pub images: Vec<Value>,
    pub textures: Vec<Value>,
    pub samplers: Vec<Value>,
    /// (image, written as sRGB) → texture index.
    index: HashMap<(AssetId<Image>, bool), usize>,
    /// Some texture reference carries `KHR_texture_transform`.
    pub transform_used: bool,
}

impl<'a> Textures<'a> {
    /// None written yet, drawn from `assets`.
    pub(super) fn new(assets: &'a Assets<Image>) -> Self {
        Self {
            assets,
            images: Vec::new(),
            textures: Vec::new(),
            samplers: Vec::new(),
            index: HashMap::default(),
            transform_used: false,
        }
    }
}

impl Textures<'_> {
    /// The texture index of `handle` for a slot whose glTF colour space is sRGB (`srgb`) or
    /// linear, writing its image on first use; None (and a line in `skipped`) when it cannot be
    /// written.
    fn texture(
        &mut self,
        buffers: &mut Buffers,
        handle: &Handle<Image>,
        srgb: bool,
        what: &str,
        skipped: &mut Vec<String>,
    ) -> Option<usize> {
        let key = (handle.id(), srgb);
        if let Some(&i) = self.index.get(&key) {
            return Some(i);
        }
        let Some(image) = self.assets.get(handle) else {
            skipped.push(format!("{what}: image not loaded"));
            return None;
        };
        let format = image.texture_descriptor.format;
        let stored_srgb = match format {
            TextureFormat::Rgba8UnormSrgb => true,
            TextureFormat::Rgba8Unorm => false,
            other => {
                skipped.push(format!(
                    "{what}: format {other:?} (only 8-bit RGBA is exported)"
                ));
                return None;
            }
        };
        let size = image.texture_descriptor.size;
        let (Some(data), 1) = (&image.data, size.depth_or_array_layers) else {
            skipped.push(format!("{what}: no CPU-side data or more than one layer"));
            return None;
        };
        let texels = (size.width * size.height * 4) as usize;
        if data.len() < texels {
            skipped.push(format!("{what}: {} bytes for {texels}", data.len()));
            return None;
        }
        let mut rgba = data[..texels].to_vec();
        if stored_srgb != srgb {
            // glTF fixes each slot's colour space; the texels are re-encoded to it (rounded to 8
            // bits again).
            skipped.push(format!(
                "{what}: {format:?} re-encoded to {} for glTF (8-bit rounding)",
                if srgb { "sRGB" } else { "linear" }
            ));
            for (i, c) in rgba.iter_mut().enumerate() {
                if i % 4 != 3 {
                    let x = *c as f32 / 255.0;
                    let y = if srgb {
                        linear_to_srgb(x)
                    } else {
                        srgb_to_linear(x)
                    };
                    *c = (y * 255.0).round().clamp(0.0, 255.0) as u8;
                }
            }
        }
        let mut png = Vec::new();
        if let Err(e) = image::ImageEncoder::write_image(
            image::codecs::png::PngEncoder::new(&mut png),
            &rgba,
            size.width,
            size.height,
            image::ExtendedColorType::Rgba8,
        ) {
            skipped.push(format!("{what}: PNG encoding failed: {e}"));
            return None;
        }
        let view = buffers.push_data(&png);
        self.images
            .push(json!({ "bufferView": view, "mimeType": "image/png" }));
        let sampler = sampler_json(&image.sampler, what, skipped);
        self.samplers.push(sampler);
        self.textures.push(json!({
            "source": self.images.len() - 1, "sampler": self.samplers.len() - 1
        }));
        let i = self.textures.len() - 1;
        self.index.insert(key, i);
        Some(i)
    }
}

fn srgb_to_linear(x: f32) -> f32 {
    if x <= 0.04045 {
        x / 12.92
    } else {
        ((x + 0.055) / 1.055).powf(2.4)
    }
}

fn linear_to_srgb(x: f32) -> f32 {
    if x <= 0.0031308 {
        x * 12.92
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

/// A glTF sampler with the image's address modes and filters. `ImageSampler::Default` is taken
/// as Bevy's `ImagePlugin` default (`ImageSamplerDescriptor::linear()`: linear, clamped).
fn sampler_json(sampler: &ImageSampler, what: &str, skipped: &mut Vec<String>) -> Value {
    let linear = ImageSamplerDescriptor::linear();
    let d = match sampler {
        ImageSampler::Default => &linear,
        ImageSampler::Descriptor(d) => d,
    };
    let mut wrap = |mode: ImageAddressMode| match mode {
        ImageAddressMode::Repeat => 10497,
        ImageAddressMode::MirrorRepeat => 33648,
        ImageAddressMode::ClampToEdge => 33071,
        ImageAddressMode::ClampToBorder => {
            skipped.push(format!("{what}: ClampToBorder (exported as clamp to edge)"));
            33071
        }
    };
    let (wrap_s, wrap_t) = (wrap(d.address_mode_u), wrap(d.address_mode_v));
    let filter = |mode: ImageFilterMode| match mode {
        ImageFilterMode::Nearest => 9728,
        ImageFilterMode::Linear => 9729,
    };
    json!({
        "wrapS": wrap_s, "wrapT": wrap_t,
        "magFilter": filter(d.mag_filter), "minFilter": filter(d.min_filter),
    })
}

/// `uv_transform` as `KHR_texture_transform`, or None for the identity. Bevy's loader builds
/// `Affine2::from_scale_angle_translation(scale, −rotation, offset)`; a transform with shear has
/// no such form and is left out.
fn texture_transform(
    t: bevy::math::Affine2,
    name: &str,
    skipped: &mut Vec<String>,
) -> Option<Value> {
    if t == bevy::math::Affine2::IDENTITY {
        return None;
    }
    let x = t.matrix2.x_axis;
    let angle = x.y.atan2(x.x);
    let det = t.matrix2.determinant();
    let scale = Vec2::new(x.length(), det / x.length().max(f32::MIN_POSITIVE));
    let rebuilt = bevy::math::Affine2::from_scale_angle_translation(scale, angle, t.translation);
    if !rebuilt.abs_diff_eq(
        t,
        1e-5 * t
            .matrix2
            .x_axis
            .length()
            .max(t.matrix2.y_axis.length())
            .max(1.0),
    ) {
        skipped.push(format!(
            "material {name:?}: uv_transform {t:?} (shear has no glTF form)"
        ));
        return None;
    }
    Some(json!({
        "offset": [t.translation.x, t.translation.y],
        "rotation": -angle,
        "scale": [scale.x, scale.y],
    }))
}
