//! Writes what the path tracer sees to a binary glTF (`.glb`), so that another renderer (the
//! Mitsuba 3 reference tool in `tools/reference`) can render exactly the scene built in code.
//!
//! Exported: every visible `Mesh3d` with a `MeshMaterial3d<StandardMaterial>` (triangle lists:
//! positions, normals, tangents, UV_0, indices) at its `GlobalTransform`; its material as glTF
//! metallic-roughness with `KHR_materials_emissive_strength`, `KHR_materials_specular`
//! (reflectance), `KHR_materials_transmission`, `KHR_materials_ior` and `KHR_materials_volume`;
//! its base colour, emissive, metallic-roughness and normal-map textures as PNG (8-bit RGBA
//! images; `uv_transform` as `KHR_texture_transform`, the sampler's address modes and filters);
//! point, spot and directional lights as `KHR_lights_punctual`, in the units and colour encoding
//! Bevy's glTF loader converts back (intensity / 4π candela, colour sRGB-encoded, `range` where
//! it is not Bevy's default of 20), the radius of sphere lights and the angular diameter of sun
//! discs in the light's `extras` under [`EXTRAS_KEY`]; and the first active perspective
//! `Camera3d`. Everything else (occlusion textures, other texture formats, infinite ranges,
//! environment maps, ambient light, clear colour) is left out, each with a warning that names it, so a round trip through
//! Bevy's loader (with [`crate::scene_file::apply_gltf_light_extras`], which
//! [`crate::PathTracerPlugin`] runs) gives back the same materials and lights.

use bevy::camera::{Camera, Camera3d, Projection};
use bevy::image::{ImageAddressMode, ImageFilterMode, ImageSampler, ImageSamplerDescriptor};
use bevy::light::{DirectionalLight, PointLight, RectLight, SpotLight};
use bevy::mesh::{Indices, PrimitiveTopology, VertexAttributeValues};
use bevy::platform::collections::HashMap;
use bevy::prelude::*;
use bevy::render::render_resource::TextureFormat;
use serde_json::{Value, json};
use std::borrow::Cow;
use std::fmt;
use std::path::Path;

/// The key of bevy_path_tracer's own data in a glTF object's `extras`. On a light of
/// `KHR_lights_punctual`: `{"bevy_path_tracer": {"radius": r}}`, the radius in metres of a
/// `PointLight` or `SpotLight` that is a sphere light, or `{"bevy_path_tracer":
/// {"sun_disc_angular_diameter": a}}`, a directional light's [`crate::SunDisc`] in radians
/// (glTF lights are points). Bevy's loader keeps `extras` as `GltfExtras`, and
/// [`crate::scene_file::apply_gltf_light_extras`] puts both back; `tools/reference` reads the
/// same key.
pub const EXTRAS_KEY: &str = "bevy_path_tracer";

/// Why a scene could not be written.
#[derive(Debug)]
pub enum ExportError {
    /// No mesh could be exported.
    Empty,
    Io(std::io::Error),
    Encode(String),
}

impl fmt::Display for ExportError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ExportError::Empty => write!(f, "the scene has no mesh that can be exported"),
            ExportError::Io(e) => write!(f, "{e}"),
            ExportError::Encode(e) => write!(f, "cannot encode the glTF: {e}"),
        }
    }
}

impl std::error::Error for ExportError {}

/// What [`export_glb`] wrote and what it left out.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ExportReport {
    pub meshes: usize,
    pub materials: usize,
    /// Textures written (one per image and colour space).
    pub textures: usize,
    pub lights: usize,
    pub camera: bool,
    /// One line per thing left out (also logged as a warning).
    pub skipped: Vec<String>,
}

/// Binary buffer under construction, with one buffer view per accessor.
#[derive(Default)]
struct Buffers {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Buffers {
    fn push(&mut self, bytes: &[u8], target: u32) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        self.views.push(json!({
            "buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len(), "target": target
        }));
        self.bin.extend_from_slice(bytes);
        self.views.len() - 1
    }

    /// A buffer view for non-vertex data (an image).
    fn push_data(&mut self, bytes: &[u8]) -> usize {
        let view = self.push(bytes, 0);
        self.views[view]
            .as_object_mut()
            .expect("a view is an object")
            .remove("target");
        view
    }

    fn vec_accessor<const N: usize>(
        &mut self,
        data: &[[f32; N]],
        kind: &str,
        bounds: bool,
    ) -> usize {
        let view = self.push(bytemuck::cast_slice(data), 34962);
        let mut accessor = json!({
            "bufferView": view, "componentType": 5126, "count": data.len(), "type": kind
        });
        if bounds {
            let mut lo = [f32::INFINITY; N];
            let mut hi = [f32::NEG_INFINITY; N];
            for v in data {
                for k in 0..N {
                    lo[k] = lo[k].min(v[k]);
                    hi[k] = hi[k].max(v[k]);
                }
            }
            accessor["min"] = json!(lo.to_vec());
            accessor["max"] = json!(hi.to_vec());
        }
        self.accessors.push(accessor);
        self.accessors.len() - 1
    }

    fn index_accessor(&mut self, indices: &[u32]) -> usize {
        let view = self.push(bytemuck::cast_slice(indices), 34963);
        self.accessors.push(json!({
            "bufferView": view, "componentType": 5125, "count": indices.len(), "type": "SCALAR"
        }));
        self.accessors.len() - 1
    }
}

/// A light's colour as Bevy's glTF loader reads it back: `Color::srgb_from_array`, sRGB-encoded
/// (the glTF spec says linear; the round trip through Bevy is what has to hold).
fn srgb3(c: Color) -> [f32; 3] {
    let c = c.to_srgba();
    [c.red, c.green, c.blue]
}

/// The glTF `range` of a point or spot light. Bevy's loader reads an absent range as 20 m, its
/// default; glTF has no way to say "no range" to it.
fn light_range(light: &mut Value, range: f32, entity: Entity, skipped: &mut Vec<String>) {
    if range > 0.0 && range.is_finite() {
        if range != 20.0 {
            light["range"] = json!(range);
        }
    } else {
        skipped.push(format!(
            "light {entity}: range {range} (Bevy's loader reads the missing range as 20)"
        ));
    }
}

fn linear3(c: Color) -> [f32; 3] {
    let c = c.to_linear();
    [c.red, c.green, c.blue]
}

fn material_json(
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
    // glTF's default: back faces culled unless double-sided. Bevy reads `cull_mode` from it.
    if m.cull_mode.is_none() && !m.double_sided {
        skipped.push(format!(
            "material {name:?}: cull_mode None without double_sided (glTF culls back faces)"
        ));
    }
    out
}

/// Images written so far, as glTF `images`, `textures` and `samplers`.
struct Textures<'a> {
    assets: &'a Assets<Image>,
    images: Vec<Value>,
    textures: Vec<Value>,
    samplers: Vec<Value>,
    /// (image, written as sRGB) → texture index.
    index: HashMap<(AssetId<Image>, bool), usize>,
    /// Some texture reference carries `KHR_texture_transform`.
    transform_used: bool,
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

fn mesh_arrays(
    mesh: &Mesh,
) -> Result<
    (
        Vec<[f32; 3]>,
        Option<Vec<[f32; 3]>>,
        Option<Vec<[f32; 4]>>,
        Option<Vec<[f32; 2]>>,
        Vec<u32>,
    ),
    String,
> {
    if mesh.primitive_topology() != PrimitiveTopology::TriangleList {
        return Err(format!(
            "topology {:?} (only triangle lists are exported)",
            mesh.primitive_topology()
        ));
    }
    let Some(VertexAttributeValues::Float32x3(positions)) =
        mesh.attribute(Mesh::ATTRIBUTE_POSITION)
    else {
        return Err("no Float32x3 positions".into());
    };
    let normals = match mesh.attribute(Mesh::ATTRIBUTE_NORMAL) {
        Some(VertexAttributeValues::Float32x3(n)) => Some(n.clone()),
        _ => None,
    };
    let tangents = match mesh.attribute(Mesh::ATTRIBUTE_TANGENT) {
        Some(VertexAttributeValues::Float32x4(t)) => Some(t.clone()),
        _ => None,
    };
    let uvs = match mesh.attribute(Mesh::ATTRIBUTE_UV_0) {
        Some(VertexAttributeValues::Float32x2(uv)) => Some(uv.clone()),
        _ => None,
    };
    let indices = match mesh.indices() {
        Some(Indices::U16(i)) => i.iter().map(|&i| i as u32).collect(),
        Some(Indices::U32(i)) => i.clone(),
        None => (0..positions.len() as u32).collect(),
    };
    Ok((positions.clone(), normals, tangents, uvs, indices))
}

fn matrix(t: &GlobalTransform) -> [f32; 16] {
    t.to_matrix().to_cols_array()
}

/// Writes the world's traced scene to `path` as `.glb`. Transforms are read from
/// `GlobalTransform`, so call it after they have propagated (after an `App::update`).
pub fn export_glb(world: &mut World, path: &Path) -> Result<ExportReport, ExportError> {
    let mut report = ExportReport::default();
    let mut buffers = Buffers::default();
    let mut nodes = Vec::new();
    let mut meshes_json = Vec::new();
    // Each distinct geometry's primitive (attributes and indices), by `mesh_index`.
    let mut primitives: Vec<Value> = Vec::new();
    let mut materials_json = Vec::new();
    let mut material_index: HashMap<AssetId<StandardMaterial>, usize> = HashMap::default();
    let mut mesh_index: HashMap<AssetId<Mesh>, usize> = HashMap::default();

    let mut query = world.query::<(
        Entity,
        &Mesh3d,
        &MeshMaterial3d<StandardMaterial>,
        &GlobalTransform,
        Option<&InheritedVisibility>,
        Option<&Name>,
    )>();
    let mut instances: Vec<_> = query
        .iter(world)
        .filter(|(.., v, _)| v.is_none_or(|v| v.get()))
        .map(|(e, m, mat, t, _, n)| (e, m.id(), mat.id(), *t, n.map(|n| n.to_string())))
        .collect();
    // Entity order keeps the file the same from run to run.
    instances.sort_by_key(|(e, ..)| *e);
    let mesh_assets = world.resource::<Assets<Mesh>>();
    let material_assets = world.resource::<Assets<StandardMaterial>>();
    let mut textures = Textures {
        assets: world.resource::<Assets<Image>>(),
        images: Vec::new(),
        textures: Vec::new(),
        samplers: Vec::new(),
        index: HashMap::default(),
        transform_used: false,
    };
    for (_, mesh_id, material_id, transform, name) in instances {
        let name = name.unwrap_or_else(|| format!("mesh {}", report.meshes));
        let Some(material) = material_assets.get(material_id) else {
            report.skipped.push(format!("{name}: material not loaded"));
            continue;
        };
        let primitive_mesh = match mesh_index.get(&mesh_id) {
            Some(&i) => Some(i),
            None => match mesh_assets.get(mesh_id).map(mesh_arrays) {
                None => {
                    report.skipped.push(format!("{name}: mesh not loaded"));
                    None
                }
                Some(Err(why)) => {
                    report.skipped.push(format!("{name}: mesh {why}"));
                    None
                }
                Some(Ok((positions, normals, tangents, uvs, indices))) => {
                    let mut attributes = serde_json::Map::new();
                    attributes.insert(
                        "POSITION".into(),
                        json!(buffers.vec_accessor(&positions, "VEC3", true)),
                    );
                    if let Some(n) = normals {
                        attributes.insert(
                            "NORMAL".into(),
                            json!(buffers.vec_accessor(&n, "VEC3", false)),
                        );
                    }
                    if let Some(t) = tangents {
                        attributes.insert(
                            "TANGENT".into(),
                            json!(buffers.vec_accessor(&t, "VEC4", false)),
                        );
                    }
                    if let Some(uv) = uvs {
                        attributes.insert(
                            "TEXCOORD_0".into(),
                            json!(buffers.vec_accessor(&uv, "VEC2", false)),
                        );
                    }
                    let indices = buffers.index_accessor(&indices);
                    primitives.push(json!({ "attributes": attributes, "indices": indices }));
                    mesh_index.insert(mesh_id, primitives.len() - 1);
                    Some(primitives.len() - 1)
                }
            },
        };
        let Some(mesh) = primitive_mesh else {
            continue;
        };
        let material = *material_index.entry(material_id).or_insert_with(|| {
            materials_json.push(material_json(
                material,
                &format!("material {}", materials_json.len()),
                &mut textures,
                &mut buffers,
                &mut report.skipped,
            ));
            materials_json.len() - 1
        });
        // One glTF mesh per instance, as a primitive carries its material; instances of one
        // geometry share its accessors.
        let mut primitive = primitives[mesh].clone();
        primitive["material"] = json!(material);
        meshes_json.push(json!({ "name": name, "primitives": [primitive] }));
        nodes.push(
            json!({ "name": name, "mesh": meshes_json.len() - 1, "matrix": matrix(&transform) }),
        );
        report.meshes += 1;
    }
    if report.meshes == 0 {
        return Err(ExportError::Empty);
    }
    let (images_json, samplers_json, textures_json, transform_used) = (
        textures.images,
        textures.samplers,
        textures.textures,
        textures.transform_used,
    );

    // Lights: Bevy's loader multiplies point and spot intensities (candela) by 4π to get lumens.
    let mut lights = Vec::new();
    let four_pi = 4.0 * std::f32::consts::PI;
    let mut light_query = world.query::<(
        Entity,
        &GlobalTransform,
        Option<&InheritedVisibility>,
        Option<&PointLight>,
        Option<&SpotLight>,
        Option<&DirectionalLight>,
        Option<&crate::SunDisc>,
    )>();
    // Hidden lights are not traced, so they are not exported either.
    let mut found: Vec<_> = light_query
        .iter(world)
        .filter(|(_, _, v, p, s, d, _)| {
            v.is_none_or(|v| v.get()) && (p.is_some() || s.is_some() || d.is_some())
        })
        .map(|(e, t, _, p, s, d, disc)| (e, *t, p.cloned(), s.cloned(), d.cloned(), disc.copied()))
        .collect();
    found.sort_by_key(|(e, ..)| *e);
    for (entity, transform, point, spot, directional, disc) in found {
        let light = if let Some(p) = point {
            let mut light = json!({ "type": "point", "color": srgb3(p.color), "intensity": p.intensity / four_pi });
            light_range(&mut light, p.range, entity, &mut report.skipped);
            if p.radius > 0.0 {
                light["extras"] = json!({ EXTRAS_KEY: { "radius": p.radius } });
            }
            light
        } else if let Some(s) = spot {
            let mut light = json!({ "type": "spot", "color": srgb3(s.color), "intensity": s.intensity / four_pi,
                    "spot": { "innerConeAngle": s.inner_angle, "outerConeAngle": s.outer_angle } });
            light_range(&mut light, s.range, entity, &mut report.skipped);
            // Bevy's loader takes a spot light's radius from its range; the extras undo that.
            if s.radius > 0.0 || light.get("range").is_some() {
                light["extras"] = json!({ EXTRAS_KEY: { "radius": s.radius.max(0.0) } });
            }
            light
        } else {
            let d = directional.expect("filtered above");
            let mut light = json!({ "type": "directional", "color": srgb3(d.color), "intensity": d.illuminance });
            // glTF lights are points; the disc travels in the extras, as a sphere's radius does.
            if let Some(disc) = disc {
                light["extras"] =
                    json!({ EXTRAS_KEY: { "sun_disc_angular_diameter": disc.angular_diameter } });
            }
            light
        };
        lights.push(light);
        nodes.push(json!({
            "name": format!("light {}", report.lights), "matrix": matrix(&transform),
            "extensions": { "KHR_lights_punctual": { "light": lights.len() - 1 } }
        }));
        report.lights += 1;
    }
    // KHR_lights_punctual has no area lights; an emissive quad would show to the camera, which
    // a RectLight does not, so these are reported rather than changed into something else.
    let mut rects = world.query::<(Entity, &RectLight, Option<&InheritedVisibility>)>();
    let mut rect_entities: Vec<Entity> = rects
        .iter(world)
        .filter(|(_, _, v)| v.is_none_or(|v| v.get()))
        .map(|(e, ..)| e)
        .collect();
    rect_entities.sort();
    for entity in rect_entities {
        report.skipped.push(format!(
            "RectLight {entity}: glTF's KHR_lights_punctual has no area lights"
        ));
    }

    let mut cameras = Vec::new();
    let mut camera_query =
        world.query_filtered::<(&GlobalTransform, &Projection, &Camera), With<Camera3d>>();
    if let Some((transform, projection, camera)) = camera_query
        .iter(world)
        .find(|(_, p, c)| c.is_active && matches!(p, Projection::Perspective(_)))
    {
        let Projection::Perspective(p) = projection else {
            unreachable!()
        };
        let aspect = camera
            .logical_viewport_size()
            .map_or(p.aspect_ratio, |s| s.x / s.y);
        cameras.push(json!({ "type": "perspective", "perspective": { "yfov": p.fov, "znear": p.near, "zfar": p.far, "aspectRatio": aspect } }));
        nodes.push(json!({ "name": "camera", "camera": 0, "matrix": matrix(transform) }));
        report.camera = true;
    }

    let mut used = vec!["KHR_lights_punctual"];
    for m in &materials_json {
        if let Some(ext) = m.get("extensions").and_then(Value::as_object) {
            used.extend(ext.keys().map(String::as_str));
        }
    }
    if transform_used {
        used.push("KHR_texture_transform");
    }
    used.sort();
    used.dedup();
    let mut root = json!({
        "asset": { "version": "2.0", "generator": concat!("bevy_path_tracer ", env!("CARGO_PKG_VERSION")) },
        "scene": 0,
        "scenes": [{ "nodes": (0..nodes.len()).collect::<Vec<_>>() }],
        "nodes": nodes,
        "meshes": meshes_json,
        "materials": materials_json,
        "accessors": buffers.accessors,
        "bufferViews": buffers.views,
        "buffers": [{ "byteLength": buffers.bin.len() }],
        "extensionsUsed": used,
    });
    if !lights.is_empty() {
        root["extensions"] = json!({ "KHR_lights_punctual": { "lights": lights } });
    }
    if !cameras.is_empty() {
        root["cameras"] = json!(cameras);
    }
    report.textures = textures_json.len();
    if !textures_json.is_empty() {
        root["images"] = json!(images_json);
        root["samplers"] = json!(samplers_json);
        root["textures"] = json!(textures_json);
    }
    report.materials = root["materials"].as_array().map_or(0, Vec::len);
    for line in &report.skipped {
        warn!("glTF export of {}: left out {line}", path.display());
    }
    let json_bytes = serde_json::to_vec(&root).map_err(|e| ExportError::Encode(e.to_string()))?;
    let glb = gltf::binary::Glb {
        header: gltf::binary::Header {
            magic: *b"glTF",
            version: 2,
            length: 0,
        },
        json: Cow::Owned(json_bytes),
        bin: Some(Cow::Owned(buffers.bin)),
    };
    let bytes = glb
        .to_vec()
        .map_err(|e| ExportError::Encode(e.to_string()))?;
    std::fs::write(path, bytes).map_err(ExportError::Io)?;
    Ok(report)
}
