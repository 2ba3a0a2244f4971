//! Every built-in scene in one window: the Cornell box, the material grid, Veach's MIS scene,
//! glass and a sunlit yard, picked from the "Scenes" window, with the path tracer's panel
//! beside it. Needs nothing downloaded.
//!
//! `--scene NAME` starts on a scene (Cornell_box, Materials, Veach_MIS, Glass, Outdoor);
//! `--screenshot FILE --samples N [--panel]` saves the window once N samples have accumulated,
//! then exits.

#[path = "support/mod.rs"]
mod support;

fn main() {
    support::app(support::scenes::DemoScene::CornellBox, true).run();
}
