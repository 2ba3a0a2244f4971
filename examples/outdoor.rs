//! A sunlit yard under a procedural sky: a `DirectionalLight` with a sun disc for soft shadows,
//! and the sky as an importance-sampled environment. Everything is made in code.
//!
//! `--screenshot FILE --samples N` saves the window once N samples have accumulated, then exits.

#[path = "support/mod.rs"]
mod support;

fn main() {
    support::app(support::scenes::DemoScene::Outdoor, false).run();
}
