//! Bevy `Mesh` → the triangle soup the tracer needs, accepting any attribute layout that has
//! positions, and refusing everything else with a reason a user can act on.

use bevy::mesh::{Indices, PrimitiveTopology, VertexAttributeValues, VertexFormat};
use bevy::prelude::*;
use rayon::prelude::*;
use std::fmt;

/// A mesh ready for BVH building: positions, unit normals and UVs per vertex, tangents (xyz,
/// bitangent sign in w) where the mesh has UVs, and triangles as vertex-index triples.
#[derive(Clone, Debug, Default)]
pub struct MeshGeometry {
    pub positions: Vec<Vec3>,
    pub normals: Vec<Vec3>,
    pub uvs: Vec<Vec2>,
    /// Empty when the mesh has neither tangents nor UVs to generate them from.
    pub tangents: Vec<Vec4>,
    pub triangles: Vec<[u32; 3]>,
    /// How many of the mesh's own normals were zero or not finite and were replaced by the
    /// faces' area-weighted normal, so that the caller can warn.
    pub repaired_normals: usize,
}

/// Why a mesh cannot be traced.
#[derive(Clone, Debug, PartialEq)]
pub enum MeshError {
    /// Only triangle lists are traced.
    Topology(PrimitiveTopology),
    /// `Mesh::ATTRIBUTE_POSITION` is missing.
    NoPositions,
    /// An attribute exists but not in a format the tracer reads.
    AttributeFormat {
        attribute: &'static str,
        format: String,
    },
    /// An attribute has a different number of values than there are positions.
    AttributeLength {
        attribute: &'static str,
        len: usize,
        vertices: usize,
    },
    /// The number of indices (or of vertices, when there are none) is not a multiple of 3.
    IndexCount(usize),
    /// An index points past the last vertex.
    IndexOutOfRange { index: u32, vertices: usize },
    /// A position is NaN or infinite.
    NonFinitePosition { vertex: usize },
    /// The mesh has no triangles.
    Empty,
    /// The mesh's data lives only in the render world (`RenderAssetUsages::RENDER_WORLD`).
    NotInMainWorld,
}

impl fmt::Display for MeshError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MeshError::Topology(t) => write!(f, "topology {t:?} is not TriangleList"),
            MeshError::NoPositions => write!(f, "it has no POSITION attribute"),
            MeshError::AttributeFormat { attribute, format } => {
                write!(
                    f,
                    "attribute {attribute} has format {format}, which is not supported"
                )
            }
            MeshError::AttributeLength {
                attribute,
                len,
                vertices,
            } => write!(
                f,
                "attribute {attribute} has {len} values for {vertices} vertices"
            ),
            MeshError::IndexCount(n) => write!(f, "{n} indices is not a multiple of 3"),
            MeshError::IndexOutOfRange { index, vertices } => {
                write!(f, "index {index} is out of range for {vertices} vertices")
            }
            MeshError::NonFinitePosition { vertex } => {
                write!(f, "vertex {vertex} has a NaN or infinite position")
            }
            MeshError::Empty => write!(f, "it has no triangles"),
            MeshError::NotInMainWorld => write!(
                f,
                "its vertex data was moved to the GPU (RenderAssetUsages without MAIN_WORLD)"
            ),
        }
    }
}

impl std::error::Error for MeshError {}

/// A mesh's vertex data copied out of the main world, its layout checked: the part of the
/// conversion that must hold the main world (extraction). Everything that reads the data
/// (validation, computed normals, MikkTSpace tangents) runs later, off the render thread, in
/// [`MeshGeometry::from_source`]. The copy is what Bevy's own extraction makes of every changed
/// mesh.
#[derive(Clone, Default)]
pub(crate) struct MeshSource {
    positions: Vec<[f32; 3]>,
    normals: Option<Vec<[f32; 3]>>,
    uvs: Option<Vec<[f32; 2]>>,
    tangents: Option<Vec<[f32; 4]>>,
    indices: Option<Indices>,
}

impl fmt::Debug for MeshSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("MeshSource")
            .field("vertices", &self.positions.len())
            .field("indices", &self.indices.as_ref().map(|i| i.len()))
            .finish_non_exhaustive()
    }
}

/// A `Float32xN` attribute's values, `None` if absent (or, for optional attributes, unreadable),
/// or the error naming its format.
macro_rules! attribute {
    ($mesh:expr, $attribute:expr, $name:literal, $variant:ident) => {
        match $mesh.try_attribute_option($attribute) {
            Ok(Some(VertexAttributeValues::$variant(v))) => Ok(Some(v.clone())),
            Ok(Some(other)) => Err(MeshError::AttributeFormat {
                attribute: $name,
                format: format!("{:?}", VertexFormat::from(other)),
            }),
            Ok(None) | Err(_) => Ok(None),
        }
    };
}

impl MeshSource {
    /// Copies the attributes the tracer reads, refusing a mesh whose layout it cannot read.
    pub fn from_mesh(mesh: &Mesh) -> Result<Self, MeshError> {
        if mesh.primitive_topology() != PrimitiveTopology::TriangleList {
            return Err(MeshError::Topology(mesh.primitive_topology()));
        }
        if mesh.try_attribute_option(Mesh::ATTRIBUTE_POSITION).is_err() {
            return Err(MeshError::NotInMainWorld);
        }
        let positions = attribute!(mesh, Mesh::ATTRIBUTE_POSITION, "POSITION", Float32x3)?
            .ok_or(MeshError::NoPositions)?;
        let vertices = positions.len();
        let check_length = |attribute, len: Option<usize>| match len {
            Some(len) if len != vertices => Err(MeshError::AttributeLength {
                attribute,
                len,
                vertices,
            }),
            _ => Ok(()),
        };
        let normals = attribute!(mesh, Mesh::ATTRIBUTE_NORMAL, "NORMAL", Float32x3)?;
        check_length("NORMAL", normals.as_ref().map(Vec::len))?;
        let uvs = attribute!(mesh, Mesh::ATTRIBUTE_UV_0, "UV_0", Float32x2)?;
        check_length("UV_0", uvs.as_ref().map(Vec::len))?;
        // Tangents in any other form are generated again rather than refused.
        let tangents = attribute!(mesh, Mesh::ATTRIBUTE_TANGENT, "TANGENT", Float32x4)
            .ok()
            .flatten()
            .filter(|t| t.len() == vertices);
        let indices = mesh
            .try_indices_option()
            .map_err(|_| MeshError::NotInMainWorld)?
            .cloned();
        Ok(Self {
            positions,
            normals,
            uvs,
            tangents,
            indices,
        })
    }
}

impl MeshGeometry {
    /// Converts a Bevy mesh: [`MeshSource::from_mesh`], then [`MeshGeometry::from_source`].
    #[cfg(any(test, feature = "testing"))]
    pub fn from_mesh(mesh: &Mesh) -> Result<Self, MeshError> {
        Self::from_source(MeshSource::from_mesh(mesh)?)
    }

    /// Converts a copied mesh. Missing normals are computed (area-weighted, from the indexed
    /// triangles); missing UVs are zero; missing tangents are generated with MikkTSpace, as
    /// Bevy's glTF loader generates them, when there are UVs.
    pub(crate) fn from_source(source: MeshSource) -> Result<Self, MeshError> {
        let positions: Vec<Vec3> = source.positions.into_iter().map(Vec3::from).collect();
        let vertices = positions.len();
        if let Some(vertex) = positions.iter().position(|p| !p.is_finite()) {
            return Err(MeshError::NonFinitePosition { vertex });
        }
        let triangles: Vec<[u32; 3]> = match source.indices {
            Some(indices) => {
                let flat: Vec<u32> = match indices {
                    Indices::U16(i) => i.into_iter().map(u32::from).collect(),
                    Indices::U32(i) => i,
                };
                if !flat.len().is_multiple_of(3) {
                    return Err(MeshError::IndexCount(flat.len()));
                }
                if let Some(&index) = flat.iter().find(|&&i| i as usize >= vertices) {
                    return Err(MeshError::IndexOutOfRange { index, vertices });
                }
                flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
            }
            None => {
                if !vertices.is_multiple_of(3) {
                    return Err(MeshError::IndexCount(vertices));
                }
                (0..vertices as u32 / 3)
                    .map(|t| [3 * t, 3 * t + 1, 3 * t + 2])
                    .collect()
            }
        };
        if triangles.is_empty() {
            return Err(MeshError::Empty);
        }
        let (normals, repaired_normals) = match source.normals {
            Some(n) => {
                let mut normals: Vec<Vec3> = n.into_iter().map(Vec3::from).collect();
                // Encoded as they are, these would shade as +z in object space whatever the
                // face's orientation.
                let bad = |n: &Vec3| n.try_normalize().is_none();
                let repaired = normals.iter().filter(|n| bad(n)).count();
                if repaired > 0 {
                    let computed = compute_vertex_normals(&positions, &triangles);
                    for (n, c) in normals.iter_mut().zip(computed) {
                        if bad(n) {
                            *n = c;
                        }
                    }
                }
                (normals, repaired)
            }
            None => (compute_vertex_normals(&positions, &triangles), 0),
        };
        let Some(uvs) = source.uvs else {
            return Ok(Self {
                uvs: vec![Vec2::ZERO; vertices],
                positions,
                normals,
                tangents: Vec::new(),
                triangles,
                repaired_normals,
            });
        };
        let uvs: Vec<Vec2> = uvs.into_iter().map(Vec2::from).collect();
        let tangents = match source.tangents {
            Some(t) => t.into_iter().map(Vec4::from).collect(),
            None => generate_tangents(&positions, &normals, &uvs, &triangles),
        };
        Ok(Self {
            positions,
            normals,
            uvs,
            tangents,
            triangles,
            repaired_normals,
        })
    }

    /// Axis-aligned bounds of the positions that triangles use.
    pub(crate) fn bounds(&self) -> (Vec3, Vec3) {
        let empty = || (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        // In parallel: for a mesh of millions of triangles, a serial pass is a noticeable part of
        // its BVH build on a many-core machine.
        self.triangles
            .par_iter()
            .fold(empty, |(lo, hi), t| {
                t.iter().fold((lo, hi), |(lo, hi), &i| {
                    let p = self.positions[i as usize];
                    (lo.min(p), hi.max(p))
                })
            })
            .reduce(empty, |a, b| (a.0.min(b.0), a.1.max(b.1)))
    }
}

/// Area-weighted vertex normals: the sum of unnormalised face normals (whose length is twice the
/// area). Vertices no triangle uses, or whose faces cancel, get +z so decoding stays finite.
fn compute_vertex_normals(positions: &[Vec3], triangles: &[[u32; 3]]) -> Vec<Vec3> {
    let mut normals = vec![Vec3::ZERO; positions.len()];
    for t in triangles {
        let [a, b, c] = t.map(|i| positions[i as usize]);
        let n = (b - a).cross(c - a);
        for &i in t {
            normals[i as usize] += n;
        }
    }
    normals
        .into_iter()
        .map(|n| n.try_normalize().unwrap_or(Vec3::Z))
        .collect()
}

/// MikkTSpace tangents through Bevy's implementation, or none where it fails (degenerate UVs).
fn generate_tangents(
    positions: &[Vec3],
    normals: &[Vec3],
    uvs: &[Vec2],
    triangles: &[[u32; 3]],
) -> Vec<Vec4> {
    let mut mesh = Mesh::new(
        PrimitiveTopology::TriangleList,
        bevy::asset::RenderAssetUsages::MAIN_WORLD,
    )
    .with_inserted_attribute(
        Mesh::ATTRIBUTE_POSITION,
        positions.iter().map(|p| p.to_array()).collect::<Vec<_>>(),
    )
    .with_inserted_attribute(
        Mesh::ATTRIBUTE_NORMAL,
        normals.iter().map(|n| n.to_array()).collect::<Vec<_>>(),
    )
    .with_inserted_attribute(
        Mesh::ATTRIBUTE_UV_0,
        uvs.iter().map(|uv| uv.to_array()).collect::<Vec<_>>(),
    )
    .with_inserted_indices(Indices::U32(triangles.iter().flatten().copied().collect()));
    match mesh.generate_tangents() {
        Ok(()) => match mesh.attribute(Mesh::ATTRIBUTE_TANGENT) {
            Some(VertexAttributeValues::Float32x4(t)) => t.iter().map(|&v| Vec4::from(v)).collect(),
            _ => Vec::new(),
        },
        Err(_) => Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevy::asset::RenderAssetUsages;

    fn mesh_with(positions: Vec<[f32; 3]>, indices: Option<Indices>) -> Mesh {
        let mut m = Mesh::new(
            PrimitiveTopology::TriangleList,
            RenderAssetUsages::default(),
        );
        m.insert_attribute(Mesh::ATTRIBUTE_POSITION, positions);
        if let Some(i) = indices {
            m.insert_indices(i);
        }
        m
    }

    #[test]
    fn tangents_are_generated_where_uvs_exist() {
        let sphere = Mesh::from(Sphere::new(1.0));
        let g = MeshGeometry::from_mesh(&sphere).unwrap();
        assert_eq!(g.tangents.len(), g.positions.len());
        // MikkTSpace tangents of a UV sphere follow increasing u, around the pole axis.
        for (t, n) in g.tangents.iter().zip(&g.normals) {
            assert!(t.truncate().dot(*n).abs() < 1e-3);
        }
        let bare = mesh_with(
            vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            None,
        );
        assert!(MeshGeometry::from_mesh(&bare).unwrap().tangents.is_empty());
    }

    #[test]
    fn accepts_u16_u32_and_unindexed_triangles() {
        let p = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        for indices in [
            Some(Indices::U16(vec![0, 1, 2])),
            Some(Indices::U32(vec![0, 1, 2])),
            None,
        ] {
            let g = MeshGeometry::from_mesh(&mesh_with(p.clone(), indices)).unwrap();
            assert_eq!(g.triangles, vec![[0, 1, 2]]);
            // Computed normal of a counter-clockwise triangle in the xy plane is +z.
            assert!(g.normals.iter().all(|n| (*n - Vec3::Z).length() < 1e-6));
            assert_eq!(g.uvs, vec![Vec2::ZERO; 3]);
        }
    }

    #[test]
    fn rejects_bad_meshes_with_reasons() {
        let p = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let lines = Mesh::new(PrimitiveTopology::LineList, RenderAssetUsages::default())
            .with_inserted_attribute(Mesh::ATTRIBUTE_POSITION, p.clone());
        assert_eq!(
            MeshGeometry::from_mesh(&lines).unwrap_err(),
            MeshError::Topology(PrimitiveTopology::LineList)
        );
        let no_pos = Mesh::new(
            PrimitiveTopology::TriangleList,
            RenderAssetUsages::default(),
        );
        assert_eq!(
            MeshGeometry::from_mesh(&no_pos).unwrap_err(),
            MeshError::NoPositions
        );
        assert_eq!(
            MeshGeometry::from_mesh(&mesh_with(p.clone(), Some(Indices::U32(vec![0, 1, 3]))))
                .unwrap_err(),
            MeshError::IndexOutOfRange {
                index: 3,
                vertices: 3
            }
        );
        assert_eq!(
            MeshGeometry::from_mesh(&mesh_with(p.clone(), Some(Indices::U32(vec![0, 1]))))
                .unwrap_err(),
            MeshError::IndexCount(2)
        );
        assert_eq!(
            MeshGeometry::from_mesh(&mesh_with(p[..2].to_vec(), None)).unwrap_err(),
            MeshError::IndexCount(2)
        );
        assert_eq!(
            MeshGeometry::from_mesh(&mesh_with(vec![], None)).unwrap_err(),
            MeshError::Empty
        );
        let mut nan = p.clone();
        nan[1][2] = f32::NAN;
        assert_eq!(
            MeshGeometry::from_mesh(&mesh_with(nan, None)).unwrap_err(),
            MeshError::NonFinitePosition { vertex: 1 }
        );
        let short_normals = mesh_with(p, None)
            .with_inserted_attribute(Mesh::ATTRIBUTE_NORMAL, vec![[0.0f32, 0.0, 1.0]]);
        assert!(matches!(
            MeshGeometry::from_mesh(&short_normals).unwrap_err(),
            MeshError::AttributeLength {
                attribute: "NORMAL",
                len: 1,
                vertices: 3
            }
        ));
        // Zero and NaN normals are repaired from the faces, and counted.
        // A floor triangle, facing +y: not the +z a bad normal used to become.
        let floor = vec![[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]];
        let bad_normals = mesh_with(floor, None).with_inserted_attribute(
            Mesh::ATTRIBUTE_NORMAL,
            vec![[0.0f32, 0.0, 0.0], [f32::NAN, 0.0, 1.0], [1.0, 0.0, 0.0]],
        );
        let g = MeshGeometry::from_mesh(&bad_normals).unwrap();
        assert_eq!(g.repaired_normals, 2);
        assert!((g.normals[0] - Vec3::Y).length() < 1e-6, "{:?}", g.normals);
        assert!((g.normals[1] - Vec3::Y).length() < 1e-6, "{:?}", g.normals);
        assert_eq!(g.normals[2], Vec3::X, "good normals are kept");
        // Every error explains itself.
        assert!(MeshError::Empty.to_string().contains("no triangles"));
    }

    #[test]
    fn bevy_primitives_convert_with_their_own_normals() {
        let g = MeshGeometry::from_mesh(&Sphere::new(1.0).mesh().ico(3).unwrap()).unwrap();
        // hexasphere subdivides each icosahedron edge into n + 1 segments.
        assert_eq!(g.triangles.len(), 20 * 4 * 4);
        for (p, n) in g.positions.iter().zip(&g.normals) {
            assert!((p.normalize() - *n).length() < 1e-3);
        }
    }
}
