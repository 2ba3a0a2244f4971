//! Everything that turns the main world's meshes, materials and instances into the scene bind
//! group that the tracing passes consume.

pub mod bvh;
pub mod energy;
pub mod extract;
pub mod gpu;
pub mod lights;
pub mod material;
pub mod merge;
pub mod mesh;
pub mod textures;
