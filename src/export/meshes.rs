//! Meshes for the glTF: each visible `Mesh3d` with a `StandardMaterial` as one glTF mesh and
//! node at its `GlobalTransform`, instances of one geometry sharing its accessors.

use super::Document;
use super::materials::{Textures, material_json};
use bevy::mesh::{Indices, PrimitiveTopology, VertexAttributeValues};
use bevy::platform::collections::HashMap;
use bevy::prelude::*;
use serde_json::{Value, json};

/// A mesh's vertex arrays as glTF stores them: positions, normals, tangents, UVs and indices.
struct MeshArrays {
    positions: Vec<[f32; 3]>,
    normals: Option<Vec<[f32; 3]>>,
    tangents: Option<Vec<[f32; 4]>>,
    uvs: Option<Vec<[f32; 2]>>,
    indices: Vec<u32>,
}

fn mesh_arrays(mesh: &Mesh) -> Result<MeshArrays, String> {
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
    Ok(MeshArrays {
        positions: positions.clone(),
        normals,
        tangents,
        uvs,
        indices,
    })
}

/// A transform as a glTF node's column-major matrix.
pub(super) fn matrix(t: &GlobalTransform) -> [f32; 16] {
    t.to_matrix().to_cols_array()
}

/// Where each mesh and material already is in the document.
#[derive(Default)]
struct Written {
    /// Each distinct geometry's primitive (attributes and indices), by mesh.
    primitives: Vec<Value>,
    mesh_index: HashMap<AssetId<Mesh>, usize>,
    material_index: HashMap<AssetId<StandardMaterial>, usize>,
}

/// Adds every visible instance (a `Mesh3d` with a `StandardMaterial`), in entity order so that
/// the file is the same from run to run, with its material and textures.
pub(super) fn export_meshes(world: &mut World, doc: &mut Document) {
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
    instances.sort_by_key(|(e, ..)| *e);
    let meshes = world.resource::<Assets<Mesh>>();
    let materials = world.resource::<Assets<StandardMaterial>>();
    let mut textures = Textures::new(world.resource::<Assets<Image>>());
    let mut written = Written::default();
    for (_, mesh_id, material_id, transform, name) in instances {
        let name = name.unwrap_or_else(|| format!("mesh {}", doc.report.meshes));
        let Some(material) = materials.get(material_id) else {
            doc.report
                .skipped
                .push(format!("{name}: material not loaded"));
            continue;
        };
        let Some(primitive) = primitive(doc, &mut written, meshes, mesh_id, &name) else {
            continue;
        };
        let material = *written
            .material_index
            .entry(material_id)
            .or_insert_with(|| {
                let json = material_json(
                    material,
                    &format!("material {}", doc.materials.len()),
                    &mut textures,
                    &mut doc.buffers,
                    &mut doc.report.skipped,
                );
                doc.materials.push(json);
                doc.materials.len() - 1
            });
        // One glTF mesh per instance, as a primitive carries its material; instances of one
        // geometry share its accessors.
        let mut primitive = written.primitives[primitive].clone();
        primitive["material"] = json!(material);
        doc.meshes
            .push(json!({ "name": name, "primitives": [primitive] }));
        let mesh = doc.meshes.len() - 1;
        doc.nodes
            .push(json!({ "name": name, "mesh": mesh, "matrix": matrix(&transform) }));
        doc.report.meshes += 1;
    }
    doc.images = textures.images;
    doc.samplers = textures.samplers;
    doc.textures = textures.textures;
    doc.texture_transform_used = textures.transform_used;
}

/// The index of mesh `id`'s primitive, writing its arrays on first use; `None` (and a line in
/// the report) where it cannot be exported.
fn primitive(
    doc: &mut Document,
    written: &mut Written,
    meshes: &Assets<Mesh>,
    id: AssetId<Mesh>,
    name: &str,
) -> Option<usize> {
    if let Some(&i) = written.mesh_index.get(&id) {
        return Some(i);
    }
    let arrays = match meshes.get(id).map(mesh_arrays) {
        None => {
            doc.report.skipped.push(format!("{name}: mesh not loaded"));
            return None;
        }
        Some(Err(why)) => {
            doc.report.skipped.push(format!("{name}: mesh {why}"));
            return None;
        }
        Some(Ok(arrays)) => arrays,
    };
    let b = &mut doc.buffers;
    let mut attributes = serde_json::Map::new();
    attributes.insert(
        "POSITION".into(),
        json!(b.vec_accessor(&arrays.positions, "VEC3", true)),
    );
    if let Some(n) = arrays.normals {
        attributes.insert("NORMAL".into(), json!(b.vec_accessor(&n, "VEC3", false)));
    }
    if let Some(t) = arrays.tangents {
        attributes.insert("TANGENT".into(), json!(b.vec_accessor(&t, "VEC4", false)));
    }
    if let Some(uv) = arrays.uvs {
        attributes.insert(
            "TEXCOORD_0".into(),
            json!(b.vec_accessor(&uv, "VEC2", false)),
        );
    }
    let indices = b.index_accessor(&arrays.indices);
    written
        .primitives
        .push(json!({ "attributes": attributes, "indices": indices }));
    written.mesh_index.insert(id, written.primitives.len() - 1);
    Some(written.primitives.len() - 1)
}
