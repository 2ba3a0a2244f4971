//! Every built-in scene in one window: the Cornell box, the material grid, Veach's MIS scene,
//! glass, a sunlit yard and a stage lit by one of each of Bevy's local lights, picked from the
//! "Scenes" window, with the path tracer's panel beside it. Needs nothing downloaded.
//!
//! `--scene NAME` starts on a scene (Cornell_box, Materials, Veach_MIS, Glass, Outdoor, Lights);
//! `--screenshot FILE --samples N [--panel]` saves the window once N samples have accumulated,
//! then exits; `--raster` starts in raster instead.

#[path = "support/mod.rs"]
mod support;

fn main() {
    support::app(support::scenes::DemoScene::CornellBox, true).run();
}
