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
//! environment maps, ambient light, clear colour) is left out, each with a warning that names
//! it, so a round trip through Bevy's loader (with the light extras, which
//! [`crate::PathTracerPlugin`] applies) gives back the same materials and lights.

mod buffers;
mod lights;
mod materials;
mod meshes;

use bevy::prelude::*;
use buffers::Buffers;
use serde_json::{Value, json};
use std::borrow::Cow;
use std::fmt;
use std::path::Path;

pub use crate::scene::gltf_extras::EXTRAS_KEY;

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

/// The glTF document under construction: its arrays, the binary buffer and the report.
#[derive(Default)]
struct Document {
    buffers: Buffers,
    nodes: Vec<Value>,
    meshes: Vec<Value>,
    materials: Vec<Value>,
    images: Vec<Value>,
    samplers: Vec<Value>,
    textures: Vec<Value>,
    /// Some texture reference carries `KHR_texture_transform`.
    texture_transform_used: bool,
    lights: Vec<Value>,
    cameras: Vec<Value>,
    report: ExportReport,
}

/// Writes the world's traced scene to `path` as `.glb`. Transforms are read from
/// `GlobalTransform`, so call it after they have propagated (after an `App::update`).
pub fn export_glb(world: &mut World, path: &Path) -> Result<ExportReport, ExportError> {
    let mut doc = Document::default();
    meshes::export_meshes(world, &mut doc);
    if doc.report.meshes == 0 {
        return Err(ExportError::Empty);
    }
    lights::export_lights(world, &mut doc);
    lights::export_camera(world, &mut doc);
    doc.report.textures = doc.textures.len();
    doc.report.materials = doc.materials.len();
    for line in &doc.report.skipped {
        warn!("glTF export of {}: left out {line}", path.display());
    }
    let (root, bin, report) = doc.finish();
    write_glb(path, &root, bin)?;
    Ok(report)
}

impl Document {
    /// The glTF JSON, with every extension its parts use declared, the binary buffer and the
    /// report.
    fn finish(self) -> (Value, Vec<u8>, ExportReport) {
        let mut used = vec!["KHR_lights_punctual"];
        for m in &self.materials {
            if let Some(ext) = m.get("extensions").and_then(Value::as_object) {
                used.extend(ext.keys().map(String::as_str));
            }
        }
        if self.texture_transform_used {
            used.push("KHR_texture_transform");
        }
        used.sort();
        used.dedup();
        let used: Vec<String> = used.into_iter().map(String::from).collect();
        let b = self.buffers;
        let mut root = json!({
            "asset": { "version": "2.0", "generator": concat!("bevy_path_tracer ", env!("CARGO_PKG_VERSION")) },
            "scene": 0,
            "scenes": [{ "nodes": (0..self.nodes.len()).collect::<Vec<_>>() }],
            "nodes": self.nodes,
            "meshes": self.meshes,
            "materials": self.materials,
            "accessors": b.accessors,
            "bufferViews": b.views,
            "buffers": [{ "byteLength": b.bin.len() }],
            "extensionsUsed": used,
        });
        if !self.lights.is_empty() {
            root["extensions"] = json!({ "KHR_lights_punctual": { "lights": self.lights } });
        }
        if !self.cameras.is_empty() {
            root["cameras"] = json!(self.cameras);
        }
        if !self.textures.is_empty() {
            root["images"] = json!(self.images);
            root["samplers"] = json!(self.samplers);
            root["textures"] = json!(self.textures);
        }
        (root, b.bin, self.report)
    }
}

/// Writes `root` and the binary buffer `bin` as a `.glb` file.
fn write_glb(path: &Path, root: &Value, bin: Vec<u8>) -> Result<(), ExportError> {
    let json_bytes = serde_json::to_vec(root).map_err(|e| ExportError::Encode(e.to_string()))?;
    let glb = gltf::binary::Glb {
        header: gltf::binary::Header {
            magic: *b"glTF",
            version: 2,
            length: 0,
        },
        json: Cow::Owned(json_bytes),
        bin: Some(Cow::Owned(bin)),
    };
    let bytes = glb
        .to_vec()
        .map_err(|e| ExportError::Encode(e.to_string()))?;
    std::fs::write(path, bytes).map_err(ExportError::Io)
}
