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
