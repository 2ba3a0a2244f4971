//! Bevy's `StandardMaterial`, path traced: a grid of spheres from smooth to rough (columns),
//! dielectric above metal (rows), and in front glass (clear, frosted, absorbing), a textured
//! sphere and a normal-mapped one, on a tiled floor under a sun and a procedural sky. Every
//! texture is made in code.
//!
//! `--screenshot FILE --samples N` saves the window once N samples have accumulated, then exits.

#[path = "support/mod.rs"]
mod support;

fn main() {
    support::app(support::scenes::DemoScene::Materials, false).run();
}
