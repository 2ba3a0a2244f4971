//! Where light comes from: emissive triangles (`emissive`, the alias table next-event estimation
//! draws from) and Bevy's light components (`punctual`, the uniform light block).

pub(crate) mod emissive;
pub(crate) mod punctual;
