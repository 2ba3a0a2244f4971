//! Internals re-exported for the crate's own integration tests (the `testing` feature, which
//! the tests turn on through the crate's dev-dependency on itself). Not a public API: nothing
//! here is stable.

pub use crate::denoise::gpu_types::{DENOISE_LAYOUTS, TILE_SIZE as DENOISE_TILE_SIZE};
pub use crate::gpu_types::*;
pub use crate::scene::GpuScene;
pub use crate::scene::bvh::nodes::{CWBVH_PAD, SLAB_EXIT_SCALE};
pub use crate::scene::energy::directional_albedo;
pub use crate::scene::features::{InstanceLevel, STACK_SIZES, SceneFeatures};
pub use crate::scene::lights::punctual::{directional_light, point_light, spot_light};
pub use crate::scene::mesh::MeshGeometry;
pub use crate::trace::schedule::WaveLayout;

/// Views in the render world that hold a frame plan (and so perhaps wave buffers), and that
/// hold a dispatch timer: both go when a camera stops path tracing.
pub fn traced_view_state(app: &mut bevy::prelude::App) -> (usize, usize) {
    let world = app.sub_app_mut(bevy::render::RenderApp).world_mut();
    let frames = world
        .query::<&crate::trace::frame::TraceFrame>()
        .iter(world)
        .count();
    let timers = world
        .query::<&crate::trace::timing::ViewTimer>()
        .iter(world)
        .count();
    (frames, timers)
}

/// Render-world views that hold denoiser state.
pub fn denoised_views(app: &mut bevy::prelude::App) -> usize {
    let world = app.sub_app_mut(bevy::render::RenderApp).world_mut();
    world
        .query::<&crate::denoise::DenoiseView>()
        .iter(world)
        .count()
}

/// Each pixel's denoiser moments from the last frame of `camera`: luminance mean and mean
/// square, history length in frames, and the share of history the temporal gradient dropped.
pub fn denoise_moments(
    app: &mut bevy::prelude::App,
    camera: bevy::prelude::Entity,
) -> Option<Vec<bevy::prelude::Vec4>> {
    use bevy::render::sync_world::MainEntity;
    let world = app.sub_app_mut(bevy::render::RenderApp).world_mut();
    let mut views = world.query::<(&MainEntity, &crate::denoise::DenoiseView)>();
    let (_, view) = views.iter(world).find(|(m, _)| m.id() == camera)?;
    let data = crate::offline::read_texture(world, &view.moments().texture, view.size, 16).ok()?;
    let texels: &[[f32; 4]] = bytemuck::cast_slice(&data);
    Some(
        texels
            .iter()
            .map(|t| bevy::prelude::Vec4::from_array(*t))
            .collect(),
    )
}
