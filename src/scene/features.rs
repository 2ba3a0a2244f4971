//! What a scene needs compiled into the shaders that trace it: the optional material features
//! its materials use, the traversal stacks its trees need, and how rays reach its BLASes. Each
//! combination is one set of pipelines (`trace::pipelines`), so a scene pays only for what it
//! uses.

use super::bvh::{BLAS_STACK_SIZE, TLAS_STACK_SIZE};
use crate::gpu_types::{
    GpuMaterial, MATERIAL_ALPHA_BLEND, MATERIAL_ALPHA_MASK, MATERIAL_CULL_BACK,
    MATERIAL_CULL_FRONT, TEXTURE_PRESENT,
};
use bevy::shader::ShaderDefVal;

/// The optional parts of the shader a scene needs, compiled in only where some material uses
/// them, and the traversal stacks its BVHs need.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SceneFeatures {
    /// Some material is alpha-masked or blended: traversal evaluates alpha at every candidate hit.
    pub alpha: bool,
    /// Some material culls faces: camera rays test facing at every candidate hit.
    pub culling: bool,
    /// Some material has a texture.
    pub textures: bool,
    /// Some material has a normal map.
    pub normal_maps: bool,
    /// Some material transmits: absorption inside solids is tracked along paths.
    pub transmission: bool,
    /// Entries of the BLAS traversal stack: the scene's deepest BLAS, rounded up to one of
    /// [`STACK_SIZES`]. WGSL zero-initialises a function's arrays on every call, so a stack
    /// sized for the deepest tree any scene might have costs every ray of every scene; sized to
    /// the scene it made the Cornell box's rays 2× faster on an H100 (docs/notes/optimisation.md).
    pub blas_stack: u32,
    /// Entries of the TLAS traversal stack, likewise.
    pub tlas_stack: u32,
    /// How rays reach the BLASes.
    pub instances: InstanceLevel,
    /// The triangle buffer holds each triangle in all three cyclic axis orders
    /// (`geometry::append_axis_order_copies`), so the triangle test reads them in its ray's
    /// order.
    pub axis_order_copies: bool,
}

/// How rays reach a scene's BLASes: through the instance tree, or straight into its one leaf.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum InstanceLevel {
    /// Through the instance tree.
    #[default]
    Tree,
    /// The tree has exactly one leaf (one mesh, or every instance merged into one BLAS): rays
    /// walk that BLAS without the tree, whose state would otherwise stay live through the whole
    /// BLAS walk.
    Single,
    /// As `Single`, and that BLAS is in world space (a merged BLAS, or one mesh whose transform
    /// is the identity), so rays go in untransformed. Skipping the transform made the rays of
    /// tray_racing's two scenes 2 % faster on an H100 (docs/notes/optimisation.md).
    SingleWorldSpace,
}

impl InstanceLevel {
    /// Rays skip the instance tree.
    pub fn is_single(self) -> bool {
        self != Self::Tree
    }
}

/// The stack sizes pipelines are compiled for, so that a scene whose BVH depth changes by a
/// level or two does not compile a new pipeline.
pub const STACK_SIZES: [u32; 6] = [8, 16, 24, 32, 48, 64];

/// The smallest of [`STACK_SIZES`] that holds a tree `depth` levels deep, capped at `max`.
/// Ordered traversal pushes at most one node per level, and the WGSL loop keeps its last slot
/// as an overflow guard, so `depth` levels need `depth + 1` entries.
pub(crate) fn stack_size(depth: usize, max: usize) -> u32 {
    let need = (depth + 1).min(max) as u32;
    STACK_SIZES
        .into_iter()
        .find(|&s| s >= need)
        .unwrap_or(max as u32)
        .min(max as u32)
}

impl Default for SceneFeatures {
    fn default() -> Self {
        Self {
            alpha: false,
            culling: false,
            textures: false,
            normal_maps: false,
            transmission: false,
            blas_stack: 16,
            tlas_stack: 8,
            instances: InstanceLevel::Tree,
            axis_order_copies: false,
        }
    }
}

impl SceneFeatures {
    /// Everything on: a pipeline that renders any scene (the BSDF probe's).
    #[cfg(feature = "diagnostics")]
    pub(crate) const ALL: Self = Self {
        alpha: true,
        culling: true,
        textures: true,
        normal_maps: true,
        transmission: true,
        blas_stack: BLAS_STACK_SIZE as u32,
        tlas_stack: TLAS_STACK_SIZE as u32,
        instances: InstanceLevel::Tree,
        // Without copies the triangle test reads the first copy, which is the triangles as they
        // are, so this form traces any scene's buffer.
        axis_order_copies: false,
    };

    /// What `materials` use.
    pub(crate) fn of(materials: &[GpuMaterial]) -> Self {
        let any = |f: &dyn Fn(&GpuMaterial) -> bool| materials.iter().any(f);
        let textured = |m: &GpuMaterial| {
            [
                m.base_color_texture,
                m.emissive_texture,
                m.metallic_roughness_texture,
                m.normal_map_texture,
            ]
            .iter()
            .any(|t| t.flags & TEXTURE_PRESENT != 0)
        };
        Self {
            alpha: any(&|m| m.flags & (MATERIAL_ALPHA_MASK | MATERIAL_ALPHA_BLEND) != 0),
            culling: any(&|m| m.flags & (MATERIAL_CULL_BACK | MATERIAL_CULL_FRONT) != 0),
            textures: any(&textured),
            normal_maps: any(&|m| m.normal_map_texture.flags & TEXTURE_PRESENT != 0),
            transmission: any(&|m| m.specular_transmission > 0.0 || m.diffuse_transmission > 0.0),
            ..Self::default()
        }
    }

    /// These features with stacks deep enough for BLASes up to `blas_depth` levels and a TLAS of
    /// `tlas_depth`.
    pub fn with_stacks(self, blas_depth: usize, tlas_depth: usize) -> Self {
        Self {
            blas_stack: stack_size(blas_depth, BLAS_STACK_SIZE),
            tlas_stack: stack_size(tlas_depth, TLAS_STACK_SIZE),
            ..self
        }
    }

    /// The shader defs that compile these features in.
    pub fn shader_defs(&self) -> Vec<ShaderDefVal> {
        let mut defs = Vec::new();
        let mut add = |on: bool, name: &str| {
            if on {
                defs.push(name.into());
            }
        };
        add(self.alpha, "ALPHA");
        add(self.culling, "CULLING");
        add(self.alpha || self.culling, "HIT_FILTER");
        add(self.textures, "TEXTURES");
        add(self.normal_maps, "NORMAL_MAPS");
        add(self.transmission, "TRANSMISSION");
        add(self.instances.is_single(), "SINGLE_INSTANCE");
        add(
            self.instances == InstanceLevel::SingleWorldSpace,
            "WORLD_SPACE_INSTANCE",
        );
        add(self.axis_order_copies, "AXIS_ORDER_COPIES");
        defs.push(ShaderDefVal::UInt(
            "BLAS_STACK_SIZE".into(),
            self.blas_stack,
        ));
        defs.push(ShaderDefVal::UInt(
            "TLAS_STACK_SIZE".into(),
            self.tlas_stack,
        ));
        defs
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stacks_hold_one_more_entry_than_the_tree_is_deep() {
        let cases = [
            (1, 8),
            (7, 8),
            (8, 16),
            (15, 16),
            (16, 24),
            (47, 48),
            (48, 64),
            (63, 64),
            (64, 64),
            (200, 64),
        ];
        for (depth, size) in cases {
            assert_eq!(stack_size(depth, 64), size, "depth {depth}");
        }
        assert_eq!(stack_size(40, 32), 32);
        let f = SceneFeatures::default().with_stacks(20, 3);
        assert_eq!((f.blas_stack, f.tlas_stack), (24, 8));
    }
}
