#define_import_path bevy_path_tracer::scene_bindings

// The scene's structs live beside the bindings that hold them, so that every module importing a
// binding also sees its type.

/// A TLAS node (BVH2) that stores the bounds of both children, so that one fetch decides which
/// children a ray enters. A child with `count == 0` is an inner node at `index`; otherwise it is
/// a leaf of `count` primitives starting at `index`. 64 bytes.
struct BvhNode {
    left_min: vec3<f32>,
    left_index: u32,
    left_max: vec3<f32>,
    left_count: u32,
    right_min: vec3<f32>,
    right_index: u32,
    right_max: vec3<f32>,
    right_count: u32,
}

/// A compressed 8-wide BLAS node (`GpuCwbvhNode`; Ylitie, Karras and Laine, HPG 2017): eight
/// child boxes quantised to 8 bits on a grid at `p` with power-of-two cells. 80 bytes.
struct CwbvhNode {
    p: vec3<f32>,
    /// Bytes 0–2: the cells' biased exponents; byte 3: the inner-child mask.
    e_imask: u32,
    child_base: u32,
    triangle_base: u32,
    /// One byte per child slot, children 0–3 in `.x`, 4–7 in `.y`.
    child_meta: vec2<u32>,
    min_x: vec2<u32>,
    max_x: vec2<u32>,
    min_y: vec2<u32>,
    max_y: vec2<u32>,
    min_z: vec2<u32>,
    max_z: vec2<u32>,
}

/// A triangle in BVH leaf order: object-space positions and the mesh-local indices of its
/// vertices (for normals and UVs). 48 bytes.
struct Triangle {
    a: vec3<f32>,
    index_a: u32,
    b: vec3<f32>,
    index_b: u32,
    c: vec3<f32>,
    index_c: u32,
}

/// Per-vertex shading attributes. `normal` is an octahedral unit vector in two snorm16 halves.
/// `tangent` is the tangent's angle about the normal in 15 bits (in the frame
/// `orthonormalize(normal)` builds), the bitangent's sign in bit 15 and, in bit 16, whether
/// there is a tangent at all (`maths::encode_tangent`). 16 bytes.
struct Vertex {
    uv: vec2<f32>,
    normal: u32,
    tangent: u32,
}

/// A placed mesh. Transforms are affine 3×4, stored as rows. The offsets locate the mesh's BLAS
/// nodes, triangles and vertices in the shared buffers. `material` holds the material's index
/// in its low 28 bits and `INSTANCE_*` flags above, so that traversal tests the rare alpha and
/// culling cases without fetching the material of every instance. 112 bytes.
struct Instance {
    world_from_object: array<vec4<f32>, 3>,
    object_from_world: array<vec4<f32>, 3>,
    node_offset: u32,
    triangle_offset: u32,
    vertex_offset: u32,
    material: u32,
}

/// Where one texture lies in `texture_atlas`: texel `offset` (x | y << 16), `size`
/// (w | h << 16), array `layer`, and `TEXTURE_*` flags (0: no texture). 16 bytes.
struct TextureRef {
    offset: u32,
    size: u32,
    layer: u32,
    flags: u32,
}

const TEXTURE_PRESENT: u32 = 1u;
/// Address mode of u in bits 1–2 and of v in bits 3–4: one of the `ADDRESS_*` values.
const TEXTURE_ADDRESS_U_SHIFT: u32 = 1u;
const TEXTURE_ADDRESS_V_SHIFT: u32 = 3u;
const ADDRESS_CLAMP: u32 = 0u;
const ADDRESS_REPEAT: u32 = 1u;
const ADDRESS_MIRROR: u32 = 2u;
const TEXTURE_NEAREST: u32 = 32u;
/// The texels are sRGB-encoded and decode to linear before filtering, as the GPU does for an
/// `*Srgb` format.
const TEXTURE_SRGB: u32 = 64u;
/// A two-channel normal map: z is reconstructed, as Bevy does for RG and BC5 normal maps.
const TEXTURE_TWO_CHANNEL: u32 = 128u;

/// A `StandardMaterial` as the tracer reads it (`scene::material`), linear RGB. Factors multiply
/// their textures, as in Bevy. `f0_dielectric` is 0.16 · (reflectance · specular_tint)²;
/// `absorption` is the Beer–Lambert coefficient per metre, −ln(attenuation_color) /
/// attenuation_distance. `uv_transform` holds the columns of the 2×2 part of Bevy's
/// `uv_transform` and `uv_offset` its translation. 176 bytes.
struct Material {
    base_color: vec4<f32>,
    emissive: vec3<f32>,
    flags: u32,
    f0_dielectric: vec3<f32>,
    perceptual_roughness: f32,
    absorption: vec3<f32>,
    metallic: f32,
    specular_transmission: f32,
    diffuse_transmission: f32,
    ior: f32,
    alpha_cutoff: f32,
    uv_transform: vec4<f32>,
    uv_offset: vec2<f32>,
    thickness: f32,
    _pad: u32,
    base_color_texture: TextureRef,
    emissive_texture: TextureRef,
    metallic_roughness_texture: TextureRef,
    normal_map_texture: TextureRef,
}

const INSTANCE_MATERIAL_MASK: u32 = 0x0fffffffu;
/// The instance's material is alpha-masked or blended.
const INSTANCE_ALPHA: u32 = 0x10000000u;
/// The instance's material culls faces.
const INSTANCE_CULL: u32 = 0x20000000u;
/// The instance's transform mirrors: raster's front face is the object-space back face.
const INSTANCE_MIRRORED: u32 = 0x40000000u;
/// The instance is a merged BLAS of other instances, in world space (`scene::bvh::
/// build_merged_blas`): its triangles name their source instance, at `vertex_offset` +
/// `index_a`, and the source's leaf-order triangle, `index_b`. Its transform is the identity.
const INSTANCE_MERGED: u32 = 0x80000000u;

const MATERIAL_UNLIT: u32 = 1u;
const MATERIAL_ALPHA_MASK: u32 = 2u;
const MATERIAL_ALPHA_BLEND: u32 = 4u;
const MATERIAL_CULL_BACK: u32 = 8u;
const MATERIAL_CULL_FRONT: u32 = 16u;
const MATERIAL_FLIP_NORMAL_Y: u32 = 32u;

/// Side of the specular albedo table, over (μ, perceptual roughness).
const SPECULAR_ALBEDO_SIZE: u32 = 32u;


// Bind group 0 of every pass that traces rays: the whole scene, produced by `scene::prepare`.
/// One slot of the alias table over emissive triangles (`scene::lights`): keep this triangle with
/// `probability`, else take slot `alias_slot`'s. 16 bytes.
struct LightTriangle {
    instance: u32,
    triangle: u32,
    probability: f32,
    alias_slot: u32,
}

/// Scene-wide constants. 128 bytes.
struct SceneInfo {
    light_count: u32,
    /// Sum over emissive triangles of luminance(Le) · area: the light-selection normaliser.
    total_light_power: f32,
    /// Triangles between one axis-order copy of the triangle buffer and the next, under
    /// `AXIS_ORDER_COPIES` (`bvh::watertight_ray` says why), else 0.
    axis_copy_stride: u32,
    _pad: u32,
    /// The instance tree's only leaf, under `SINGLE_INSTANCE` (zeroed otherwise). A uniform
    /// read the same by every lane is a constant operand on NVIDIA, where a storage read takes a
    /// load and registers for the whole walk: reading the instance as constants made tray_racing's
    /// rays 1.3 % faster on an H200 (docs/notes/optimisation.md, "Kept").
    single_instance: Instance,
}

/// A Bevy point, spot, directional or rect light, which rays never hit as scene geometry (as in
/// Bevy's raster, it neither occludes nor shows to the camera). `intensity` is linear RGB times
/// candela (point, spot: Bevy's lumens / 4π), lux (directional) or nits (rect: Bevy's lumens /
/// (π · area), the radiance of a one-sided Lambertian emitter). `direction` is the spot's axis,
/// the direction towards a directional light, or the unit normal of a rect light's emitting
/// face. A sphere light has `radius` > 0; a sun disc has `one_minus_cos_angular_radius` > 0; a
/// rect light spans `position` ± `half_width` ± `half_height`, of `area` m². 96 bytes.
struct PunctualLight {
    position: vec3<f32>,
    kind: u32,
    intensity: vec3<f32>,
    radius: f32,
    direction: vec3<f32>,
    inverse_range_squared: f32,
    half_width: vec3<f32>,
    spot_scale: f32,
    half_height: vec3<f32>,
    spot_offset: f32,
    one_minus_cos_angular_radius: f32,
    area: f32,
    _pad_a: u32,
    _pad_b: u32,
}

const LIGHT_KIND_POINT: u32 = 0u;
const LIGHT_KIND_SPOT: u32 = 1u;
const LIGHT_KIND_DIRECTIONAL: u32 = 2u;
const LIGHT_KIND_RECT: u32 = 3u;
const MAX_PUNCTUAL_LIGHTS: u32 = 64u;

/// 6160 bytes.
struct PunctualLights {
    lights: array<PunctualLight, 64>,
    count: u32,
}

@group(0) @binding(0) var<storage, read> tlas_nodes: array<BvhNode>;
/// `CwbvhNode`s as five 16-byte words each, so that a node is read with five 128-bit loads
/// (`bvh::load_cwbvh_node`) rather than member by member.
@group(0) @binding(1) var<storage, read> blas_nodes: array<vec4<u32>>;
/// `Triangle`s as three 16-byte words each, read with three 128-bit loads (`load_triangle`).
@group(0) @binding(2) var<storage, read> triangles: array<vec4<u32>>;
@group(0) @binding(3) var<storage, read> vertices: array<Vertex>;
@group(0) @binding(4) var<storage, read> instances: array<Instance>;
@group(0) @binding(5) var<storage, read> materials: array<Material>;
@group(0) @binding(6) var<storage, read> lights: array<LightTriangle>;
@group(0) @binding(7) var<uniform> scene_info: SceneInfo;
@group(0) @binding(8) var<uniform> punctual_lights: PunctualLights;
/// E(μ, α) of GGX with F = 1 (`scene::energy`): x is μ, y is perceptual roughness. A texture,
/// not a uniform array, because lookups diverge across a warp, which a texture cache serves and
/// a constant cache serialises.
@group(0) @binding(9) var specular_albedo: texture_2d<f32>;
/// Every material texture, packed into the layers of one rgba8 array (`scene::textures`) and
/// read with `textureLoad`, so that any number of textures of any size fits the default limits.
@group(0) @binding(10) var texture_atlas: texture_2d_array<f32>;

/// Triangle `i` of the shared triangle buffer.
fn load_triangle(i: u32) -> Triangle {
    let a = triangles[3u * i];
    let b = triangles[3u * i + 1u];
    let c = triangles[3u * i + 2u];
    return Triangle(bitcast<vec3<f32>>(a.xyz), a.w, bitcast<vec3<f32>>(b.xyz), b.w, bitcast<vec3<f32>>(c.xyz), c.w);
}
