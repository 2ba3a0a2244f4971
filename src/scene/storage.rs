//! Uploads of the scene's arrays as storage buffers.

use bevy::render::{
    render_resource::{Buffer, BufferInitDescriptor, BufferUsages},
    renderer::RenderDevice,
};
use bytemuck::Pod;

/// A storage buffer holding `data`. Storage buffers may not be empty: an empty list uploads one
/// zeroed element, which no valid index reaches.
pub(crate) fn storage_buffer<T: Pod + Default>(
    device: &RenderDevice,
    label: &str,
    data: &[T],
) -> Buffer {
    let fallback = [T::default()];
    let data = if data.is_empty() { &fallback[..] } else { data };
    device.create_buffer_with_data(&BufferInitDescriptor {
        label: Some(label),
        contents: bytemuck::cast_slice(data),
        usage: BufferUsages::STORAGE | BufferUsages::COPY_SRC,
    })
}
