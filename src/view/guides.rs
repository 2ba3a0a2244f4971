//! The guides of a real-time view: what the tracer's own first hit of each pixel saw (where, which
//! way it faced, which object, its albedo, the emission seen there), written by the trace kernels
//! (`guides.wgsl`) for the denoiser to read. A progressive view binds 1×1 stand-ins, which its
//! kernels never write.

use bevy::prelude::*;
use bevy::render::{
    render_resource::{
        Extent3d, Texture, TextureDescriptor, TextureDimension, TextureFormat, TextureUsages,
        TextureView, TextureViewDescriptor,
    },
    renderer::RenderDevice,
};

/// The first hit's world position in `xyz` and its distance along the camera ray in `w`
/// (−1 where the ray escaped).
pub(crate) const GUIDE_POSITION_FORMAT: TextureFormat = TextureFormat::Rgba32Float;
/// The first hit's shading normal (octahedral, two snorm16), its GPU instance (`NO_HIT` where
/// the ray escaped), its albedo (11-11-10 unorm) and its perceptual roughness (unorm16).
pub(crate) const GUIDE_SURFACE_FORMAT: TextureFormat = TextureFormat::Rgba32Uint;
/// The emission the camera ray saw at its first hit (or in the environment), which the
/// denoiser passes through unfiltered.
pub(crate) const GUIDE_EMISSION_FORMAT: TextureFormat = TextureFormat::Rgba32Float;

/// A texture a view's passes write as storage and read as a texture, with its view.
pub(crate) struct ViewTexture {
    pub texture: Texture,
    pub view: TextureView,
}

/// A view's three guide textures, each of the view's size.
pub(crate) struct GuideTextures {
    pub position: ViewTexture,
    pub surface: ViewTexture,
    pub emission: ViewTexture,
}

impl GuideTextures {
    /// Guides for a view of `size` pixels; 1×1 stand-ins where `size` is `None` (a progressive
    /// view, whose kernels bind them but never write them).
    pub(crate) fn new(device: &RenderDevice, size: Option<UVec2>) -> Self {
        let size = size.unwrap_or(UVec2::ONE);
        let make = |label, format| view_texture(device, label, format, size);
        Self {
            position: make("path_tracer_guide_position", GUIDE_POSITION_FORMAT),
            surface: make("path_tracer_guide_surface", GUIDE_SURFACE_FORMAT),
            emission: make("path_tracer_guide_emission", GUIDE_EMISSION_FORMAT),
        }
    }
}

/// A 2D texture of `size` texels that compute passes write as storage and read as a texture.
pub(crate) fn view_texture(
    device: &RenderDevice,
    label: &'static str,
    format: TextureFormat,
    size: UVec2,
) -> ViewTexture {
    let texture = device.create_texture(&TextureDescriptor {
        label: Some(label),
        size: Extent3d {
            width: size.x,
            height: size.y,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: TextureDimension::D2,
        format,
        // COPY_SRC: the denoised image is read back (`offline::read_displayed`).
        usage: TextureUsages::STORAGE_BINDING
            | TextureUsages::TEXTURE_BINDING
            | TextureUsages::COPY_SRC,
        view_formats: &[],
    });
    let view = texture.create_view(&TextureViewDescriptor::default());
    ViewTexture { texture, view }
}
