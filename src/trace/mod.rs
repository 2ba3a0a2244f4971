//! The passes that consume the scene: per-view accumulation and the `Core3d` path-trace system.

pub mod accumulate;
pub mod dispatch;
pub mod environment;
pub mod kernel_times;
pub mod pass;
