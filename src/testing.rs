//! Internals re-exported for the crate's own integration tests (the `testing` feature, which
//! the tests turn on through the crate's dev-dependency on itself). Not a public API: nothing
//! here is stable.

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
