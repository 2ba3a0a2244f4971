//! Where each GPU instance's points were in the previous denoised frame, so that the temporal
//! pass finds a moving object's history where the object was (`InstanceMotion` in
//! `denoise.wgsl`): the previous world-from-object transform times this frame's
//! object-from-world, and the entity as the object's identity, which GPU instance indices (laid
//! out again whenever the scene changes) are not. Built only while a view denoises.

use super::gpu_types::GpuInstanceMotion;
use crate::maths::affine_rows;
use crate::scene::GpuScene;
use bevy::platform::collections::HashMap;
use bevy::prelude::*;
use bevy::render::{
    render_resource::{Buffer, BufferDescriptor, BufferUsages},
    renderer::{RenderDevice, RenderQueue},
};

/// The motion of every GPU instance since the previous denoised frame.
#[derive(Resource, Default)]
pub(crate) struct InstanceMotions {
    /// One `GpuInstanceMotion` per GPU instance (at least one).
    pub buffer: Option<Buffer>,
    /// Grows whenever `buffer` is replaced, so that bind groups holding it follow.
    pub version: u64,
    /// Each entity's world-from-object transform at the previous denoised frame.
    previous: HashMap<Entity, Mat4>,
    /// The scene's instance generation the buffer was written for, and whether anything moved
    /// then (a still scene builds and writes nothing frame after frame).
    written: Option<(u64, bool)>,
}

impl InstanceMotions {
    /// Brings the motions up to this frame's instances; call once per frame in which a view
    /// denoises, after the scene is prepared.
    pub(crate) fn update(&mut self, scene: &GpuScene, device: &RenderDevice, queue: &RenderQueue) {
        // Transforms change only with the instance generation: a still scene whose motions
        // were written as still has nothing new.
        if self.buffer.is_some() && self.written == Some((scene.instance_generation, false)) {
            return;
        }
        let current: HashMap<Entity, Mat4> = scene
            .instances
            .iter()
            .zip(&scene.instance_transforms)
            .filter_map(|(i, t)| i.as_ref().map(|(e, _)| (*e, *t)))
            .collect();
        let moved = current
            .iter()
            .any(|(e, t)| self.previous.get(e).is_some_and(|p| p != t));
        let motions = motions(scene, &self.previous);
        self.upload(&motions, device, queue);
        self.written = Some((scene.instance_generation, moved));
        self.previous = current;
    }

    fn upload(
        &mut self,
        motions: &[GpuInstanceMotion],
        device: &RenderDevice,
        queue: &RenderQueue,
    ) {
        let bytes = (motions.len().max(1) * size_of::<GpuInstanceMotion>()) as u64;
        if self.buffer.as_ref().is_none_or(|b| b.size() < bytes) {
            self.buffer = Some(device.create_buffer(&BufferDescriptor {
                label: Some("path_tracer_instance_motion"),
                size: bytes.next_power_of_two(),
                usage: BufferUsages::STORAGE | BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }));
            self.version += 1;
        }
        if !motions.is_empty() {
            let buffer = self.buffer.as_ref().expect("made above");
            queue.write_buffer(buffer, 0, bytemuck::cast_slice(motions));
        }
    }
}

/// Each GPU instance's motion from `previous` (the merged BLAS, which no hit reports, and
/// instances new this frame stand still).
fn motions(scene: &GpuScene, previous: &HashMap<Entity, Mat4>) -> Vec<GpuInstanceMotion> {
    scene
        .instances
        .iter()
        .zip(&scene.instance_transforms)
        .map(|(instance, &current)| {
            let Some((entity, _)) = instance else {
                return GpuInstanceMotion {
                    previous_from_current: affine_rows(Mat4::IDENTITY),
                    ..default()
                };
            };
            let before = previous.get(entity).copied().unwrap_or(current);
            GpuInstanceMotion {
                previous_from_current: affine_rows(before * current.inverse()),
                object: entity.index_u32(),
                _pad: [0; 3],
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A point on an object that moved is mapped back to where it was.
    #[test]
    fn previous_from_current_maps_a_moved_point_back() {
        let before = Mat4::from_rotation_translation(Quat::from_rotation_y(0.3), Vec3::X);
        let now =
            Mat4::from_rotation_translation(Quat::from_rotation_y(0.5), Vec3::new(1.0, 2.0, 0.0));
        let local = Vec3::new(0.2, -0.4, 0.7);
        let m = affine_rows(before * now.inverse());
        let p = now.transform_point3(local).extend(1.0);
        let back = Vec3::new(
            Vec4::from(m[0]).dot(p),
            Vec4::from(m[1]).dot(p),
            Vec4::from(m[2]).dot(p),
        );
        assert!(
            back.distance(before.transform_point3(local)) < 1e-5,
            "{back}"
        );
    }
}
