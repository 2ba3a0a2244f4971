//! The Cornell box, built in code from the published measurements, path traced in a window
//! with the path tracer's panel (its Controls section lists the keys).
//!
//! `--screenshot FILE --samples N` saves the window once N samples have accumulated, then exits.

#[path = "support/mod.rs"]
mod support;

fn main() {
    support::app(support::scenes::DemoScene::CornellBox, false).run();
}
