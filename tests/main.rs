//! One integration-test binary (so Bevy links once). Every GPU test runs the real WGSL through
//! the real Bevy renderer on whatever Vulkan adapter exists: Mesa lavapipe in CI.

mod analytic;
mod bsdf;
mod camera;
mod common;
mod denoise;
mod environment;
mod export;
mod kernel_times;
mod layout;
mod lights;
mod materials;
mod reference;
mod reset;
mod shaders;
mod throughput;
mod traversal;
mod ui;
