//! Rust twins of the structs in `shaders/types.wgsl` and `shaders/scene_bindings.wgsl`: same names without the `Gpu` prefix, same
//! fields in the same order, explicit padding. Sizes are asserted here and compared against the
//! WGSL by a test that parses the shader with naga.

use bytemuck::{Pod, Zeroable};

/// Marks a ray that hit nothing; `NO_HIT` in WGSL.
#[cfg(feature = "diagnostics")]
pub const NO_HIT: u32 = u32::MAX;

/// See `BvhNode` in `types.wgsl`. 64 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuBvhNode {
    pub left_min: [f32; 3],
    pub left_index: u32,
    pub left_max: [f32; 3],
    pub left_count: u32,
    pub right_min: [f32; 3],
    pub right_index: u32,
    pub right_max: [f32; 3],
    pub right_count: u32,
}

/// See `CwbvhNode` in `scene_bindings.wgsl`: obvhs's compressed 8-wide node
/// (`obvhs::cwbvh::node::CwBvhNode`, Ylitie, Karras and Laine, "Efficient Incoherent Ray
/// Traversal on GPUs Through Compressed Wide BVHs", HPG 2017), byte for byte, with its byte
/// arrays read as little-endian words. 80 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuCwbvhNode {
    /// The origin of the children's quantisation grid (the node box's minimum).
    pub p: [f32; 3],
    /// Bytes 0–2: the biased exponents of the grid's cell size per axis; byte 3: which child
    /// slots are inner nodes.
    pub e_imask: u32,
    /// First child node, relative to the mesh's first node.
    pub child_base: u32,
    /// First triangle of the node's leaves, in the mesh's leaf order.
    pub triangle_base: u32,
    /// One byte per child slot: for leaves, the triangle offset (low 5 bits) and the count in
    /// unary (high 3); for inner nodes, 24 + the slot; 0 for an empty slot.
    pub child_meta: [u32; 2],
    /// Quantised child boxes, one byte per slot.
    pub min_x: [u32; 2],
    pub max_x: [u32; 2],
    pub min_y: [u32; 2],
    pub max_y: [u32; 2],
    pub min_z: [u32; 2],
    pub max_z: [u32; 2],
}

/// See `Triangle` in `types.wgsl`. 48 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuTriangle {
    pub a: [f32; 3],
    pub index_a: u32,
    pub b: [f32; 3],
    pub index_b: u32,
    pub c: [f32; 3],
    pub index_c: u32,
}

/// See `Vertex` in `scene_bindings.wgsl`. 16 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuVertex {
    pub uv: [f32; 2],
    pub normal: u32,
    pub tangent: u32,
}

/// See `Instance` in `types.wgsl`. 112 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuInstance {
    pub world_from_object: [[f32; 4]; 3],
    pub object_from_world: [[f32; 4]; 3],
    pub node_offset: u32,
    pub triangle_offset: u32,
    pub vertex_offset: u32,
    pub material: u32,
}

/// See `TextureRef` in `scene_bindings.wgsl`. 16 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Pod, Zeroable)]
pub struct GpuTextureRef {
    pub offset: u32,
    pub size: u32,
    pub layer: u32,
    pub flags: u32,
}

/// `TextureRef::flags`: a texture is bound.
pub const TEXTURE_PRESENT: u32 = 1;
/// Shift of u's address mode in `TextureRef::flags`.
pub const TEXTURE_ADDRESS_U_SHIFT: u32 = 1;
/// Shift of v's address mode in `TextureRef::flags`.
pub const TEXTURE_ADDRESS_V_SHIFT: u32 = 3;
/// Address mode: clamp to edge (also used for clamp-to-border).
pub const ADDRESS_CLAMP: u32 = 0;
/// Address mode: repeat.
pub const ADDRESS_REPEAT: u32 = 1;
/// Address mode: mirrored repeat.
pub const ADDRESS_MIRROR: u32 = 2;
/// `TextureRef::flags`: nearest-texel filtering instead of bilinear.
pub const TEXTURE_NEAREST: u32 = 32;
/// `TextureRef::flags`: texels are sRGB-encoded.
pub const TEXTURE_SRGB: u32 = 64;
/// `TextureRef::flags`: a two-channel normal map (z reconstructed).
pub const TEXTURE_TWO_CHANNEL: u32 = 128;

/// See `Material` in `scene_bindings.wgsl`. 176 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuMaterial {
    pub base_color: [f32; 4],
    pub emissive: [f32; 3],
    pub flags: u32,
    pub f0_dielectric: [f32; 3],
    pub perceptual_roughness: f32,
    pub absorption: [f32; 3],
    pub metallic: f32,
    pub specular_transmission: f32,
    pub diffuse_transmission: f32,
    pub ior: f32,
    pub alpha_cutoff: f32,
    pub uv_transform: [f32; 4],
    pub uv_offset: [f32; 2],
    pub thickness: f32,
    pub _pad: u32,
    pub base_color_texture: GpuTextureRef,
    pub emissive_texture: GpuTextureRef,
    pub metallic_roughness_texture: GpuTextureRef,
    pub normal_map_texture: GpuTextureRef,
}

/// `Instance::material`: the bits that hold the material index.
pub const INSTANCE_MATERIAL_MASK: u32 = 0x0fff_ffff;
/// `Instance::material`: the material is alpha-masked or blended.
pub const INSTANCE_ALPHA: u32 = 0x1000_0000;
/// `Instance::material`: the material culls faces.
pub const INSTANCE_CULL: u32 = 0x2000_0000;
/// `Instance::material` flag: the instance's transform mirrors (negative determinant), so the
/// winding raster calls front-facing is the object-space back face (Bevy's raster culls in
/// screen space; its glTF loader gives mirrored nodes `cull_mode: Front` for that reason).
pub const INSTANCE_MIRRORED: u32 = 0x4000_0000;
/// `Instance::material` flag: the instance is a merged BLAS of other instances in world space
/// (`scene::bvh::build_merged_blas`). Its triangles name their source instance, at
/// `vertex_offset + index_a`, and the source's leaf-order triangle, `index_b`; hits report the
/// source, so shading and light sampling never see the merged instance.
pub const INSTANCE_MERGED: u32 = 0x8000_0000;

/// `Material::flags`: emits its base colour and scatters nothing.
pub const MATERIAL_UNLIT: u32 = 1;
/// `Material::flags`: `AlphaMode::Mask`, hits below `alpha_cutoff` pass.
pub const MATERIAL_ALPHA_MASK: u32 = 2;
/// `Material::flags`: stochastic opacity, a hit counts with probability alpha.
pub const MATERIAL_ALPHA_BLEND: u32 = 4;
/// `Material::flags`: camera rays pass through back faces.
pub const MATERIAL_CULL_BACK: u32 = 8;
/// `Material::flags`: camera rays pass through front faces.
pub const MATERIAL_CULL_FRONT: u32 = 16;
/// `Material::flags`: the normal map's green channel points down (`flip_normal_map_y`).
pub const MATERIAL_FLIP_NORMAL_Y: u32 = 32;

/// Side of the specular albedo table; `SPECULAR_ALBEDO_SIZE` in WGSL.
pub const SPECULAR_ALBEDO_SIZE: usize = 32;

/// The texels of `specular_albedo` in `scene_bindings.wgsl` (an r32float texture), row-major by
/// roughness.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct GpuSpecularAlbedo {
    pub values: [f32; SPECULAR_ALBEDO_SIZE * SPECULAR_ALBEDO_SIZE],
}

/// See `LightTriangle` in `scene_bindings.wgsl`. 16 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuLightTriangle {
    pub instance: u32,
    pub triangle: u32,
    pub probability: f32,
    pub alias_slot: u32,
}

/// See `SceneInfo` in `scene_bindings.wgsl`. 128 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuSceneInfo {
    pub light_count: u32,
    pub total_light_power: f32,
    /// Triangles between one axis-order copy and the next (`AXIS_ORDER_COPIES`), else 0.
    pub axis_copy_stride: u32,
    pub _pad: u32,
    /// The instance tree's only leaf when rays skip the tree (`InstanceLevel::is_single`), else
    /// zeroed.
    pub single_instance: GpuInstance,
}

/// See `PunctualLight` in `scene_bindings.wgsl`. 96 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuPunctualLight {
    pub position: [f32; 3],
    pub kind: u32,
    pub intensity: [f32; 3],
    pub radius: f32,
    pub direction: [f32; 3],
    pub inverse_range_squared: f32,
    pub half_width: [f32; 3],
    pub spot_scale: f32,
    pub half_height: [f32; 3],
    pub spot_offset: f32,
    pub one_minus_cos_angular_radius: f32,
    pub area: f32,
    pub _pad: [u32; 2],
}

/// `PunctualLight::kind` of a point light.
pub const LIGHT_KIND_POINT: u32 = 0;
/// `PunctualLight::kind` of a spot light.
pub const LIGHT_KIND_SPOT: u32 = 1;
/// `PunctualLight::kind` of a directional light.
pub const LIGHT_KIND_DIRECTIONAL: u32 = 2;
/// `PunctualLight::kind` of a rectangular area light (Bevy's `RectLight`).
pub const LIGHT_KIND_RECT: u32 = 3;
/// Capacity of `PunctualLights`, a uniform array; the brightest lights beyond it are dropped
/// with a warning.
pub const MAX_PUNCTUAL_LIGHTS: usize = 64;

/// See `PunctualLights` in `scene_bindings.wgsl`. 6160 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct GpuPunctualLights {
    pub lights: [GpuPunctualLight; MAX_PUNCTUAL_LIGHTS],
    pub count: u32,
    pub _pad: [u32; 3],
}

impl Default for GpuPunctualLights {
    fn default() -> Self {
        Self::zeroed()
    }
}

/// See `Environment` in `environment.wgsl`. 80 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuEnvironment {
    pub env_from_world: [[f32; 4]; 4],
    pub size: [u32; 2],
    pub total: f32,
    pub cdf_width: u32,
}

/// See `View` in `types.wgsl`. 128 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuView {
    pub world_from_clip: [[f32; 4]; 4],
    pub origin: [u32; 2],
    pub size: [u32; 2],
    pub ambient: [f32; 3],
    pub exposure: f32,
    pub sample_base: u32,
    pub sample_count: u32,
    pub max_bounces: u32,
    pub seed: u32,
    pub light_sampling: u32,
    pub russian_roulette_depth: u32,
    pub firefly_clamp: f32,
    /// Side of the pixel blocks traced as one (1 at full quality; more for a motion preview).
    pub pixel_size: u32,
    /// How the dispatch spreads paths over threads: see [`crate::trace::schedule::TraceLayout`].
    pub sample_lanes: u32,
    pub tile_width: u32,
    /// Paths per wave of the wavefront schedule: see [`crate::trace::schedule::WaveLayout`].
    pub wave_paths: u32,
    /// Shadow rays one path vertex can queue under the wavefront schedule.
    pub shadow_slots: u32,
}

/// `View::light_sampling`: both strategies, weighted by the power heuristic.
pub const LIGHT_SAMPLING_MIS: u32 = 0;
/// `View::light_sampling`: next-event estimation only.
pub const LIGHT_SAMPLING_LIGHTS: u32 = 1;
/// `View::light_sampling`: BSDF sampling only.
pub const LIGHT_SAMPLING_BSDF: u32 = 2;

/// See `AccumulatedPixel` in `types.wgsl`. 32 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuAccumulatedPixel {
    pub sum: [f32; 4],
    pub compensation: [f32; 4],
}

const _: () = assert!(size_of::<GpuBvhNode>() == 64);
const _: () = assert!(size_of::<GpuCwbvhNode>() == 80);
const _: () = assert!(size_of::<GpuTriangle>() == 48);
const _: () = assert!(size_of::<GpuVertex>() == 16);
const _: () = assert!(size_of::<GpuInstance>() == 112);
const _: () = assert!(size_of::<GpuMaterial>() == 176);
const _: () = assert!(size_of::<GpuTextureRef>() == 16);
const _: () = assert!(size_of::<GpuView>() == 144);
const _: () = assert!(size_of::<GpuEnvironment>() == 80);
const _: () = assert!(size_of::<GpuPunctualLight>() == 96);
const _: () = assert!(size_of::<GpuPunctualLights>() == 96 * MAX_PUNCTUAL_LIGHTS + 16);
const _: () = assert!(size_of::<GpuLightTriangle>() == 16);
const _: () = assert!(size_of::<GpuSceneInfo>() == 128);
const _: () = assert!(size_of::<GpuAccumulatedPixel>() == 32);

/// Every shared struct's WGSL name and Rust size, for the layout test.
#[cfg(feature = "testing")]
pub const SHARED_LAYOUTS: &[(&str, usize)] = &[
    ("BvhNode", size_of::<GpuBvhNode>()),
    ("CwbvhNode", size_of::<GpuCwbvhNode>()),
    ("Triangle", size_of::<GpuTriangle>()),
    ("Vertex", size_of::<GpuVertex>()),
    ("Instance", size_of::<GpuInstance>()),
    ("Material", size_of::<GpuMaterial>()),
    ("TextureRef", size_of::<GpuTextureRef>()),
    ("LightTriangle", size_of::<GpuLightTriangle>()),
    ("SceneInfo", size_of::<GpuSceneInfo>()),
    ("PunctualLight", size_of::<GpuPunctualLight>()),
    ("PunctualLights", size_of::<GpuPunctualLights>()),
    ("View", size_of::<GpuView>()),
    ("Environment", size_of::<GpuEnvironment>()),
    ("AccumulatedPixel", size_of::<GpuAccumulatedPixel>()),
];

/// Layout entries for the structs above, whose sizes come from `size_of` (they are `Pod`
/// mirrors, not `ShaderType`s).
pub mod bindings {
    use bevy::render::render_resource::{
        BindGroupLayoutEntryBuilder,
        binding_types::{storage_buffer_read_only_sized, uniform_buffer_sized},
    };
    use std::num::NonZeroU64;

    fn size<T>() -> Option<NonZeroU64> {
        NonZeroU64::new(size_of::<T>() as u64)
    }

    /// `var<storage, read> array<T>`.
    pub fn read_only_storage<T>() -> BindGroupLayoutEntryBuilder {
        storage_buffer_read_only_sized(false, size::<T>())
    }

    /// `var<uniform> T`.
    pub fn uniform<T>() -> BindGroupLayoutEntryBuilder {
        uniform_buffer_sized(false, size::<T>())
    }
}
