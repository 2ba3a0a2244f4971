//! An egui panel for path-traced cameras: the mode, the tracer's settings, tonemapping and
//! exposure, live statistics and progress, and reset / pause / save image, with keyboard
//! shortcuts. Needs the `ui` cargo feature.
//!
//! Every button sends a [`PathTracerAction`], which apps (and tests) can also send themselves;
//! [`PathTracerUiPlugin::headless`] handles the actions without drawing a panel.

mod panel;
mod save;

use crate::settings::{PathTracer, PathTracerMode, PathTracerStats};
use crate::view::readback::{AccumulationRead, ReadAccumulation, RenderedImage};
use bevy::camera::{Exposure, RenderTarget};
use bevy::prelude::*;
use bevy::render::diagnostic::RenderDiagnosticsPlugin;
use bevy::render::view::screenshot::{Screenshot, ScreenshotCaptured};
use bevy::window::WindowRef;
use bevy_egui::{EguiPlugin, EguiPrimaryContextPass};
use save::{PendingSave, finish_saves, store_accumulation};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// A camera waiting for a copy of its image to set its exposure from.
#[derive(Component)]
struct PendingAutoExposure;

/// The EV100 at which an image of log-average luminance `key` shows as middle grey: Bevy's
/// exposure is 1 / (1.2 · 2^EV100), so 0.18 = key / (1.2 · 2^EV100).
pub fn auto_ev100(image: &RenderedImage) -> Option<f32> {
    let n = image.radiance.len();
    if n == 0 {
        return None;
    }
    // Black pixels (escaping rays, shadows) would drag a plain log-average to zero.
    let log_sum: f64 = image
        .radiance
        .iter()
        .map(|c| (crate::maths::luminance(*c).max(0.0) as f64 + 1e-4).ln())
        .sum();
    let key = (log_sum / n as f64).exp() as f32;
    let ev100 = (key / (0.18 * 1.2)).log2();
    ev100.is_finite().then_some(ev100)
}

/// The panel and the actions behind it, for the first active camera with a [`PathTracer`].
///
/// Shortcuts (unless [`PathTracerUi::key_bindings`] is off, and never while egui has the
/// keyboard): Space toggles raster ⇄ path traced, R restarts accumulation, P pauses, X sets the
/// exposure from the image, F12 saves the image, H hides the panel.
pub struct PathTracerUiPlugin {
    /// Draw the egui panel (`false`: handle [`PathTracerAction`]s and shortcuts only).
    pub panel: bool,
}

impl Default for PathTracerUiPlugin {
    fn default() -> Self {
        Self { panel: true }
    }
}

impl PathTracerUiPlugin {
    /// The actions without the panel, for apps without a window.
    pub fn headless() -> Self {
        Self { panel: false }
    }
}

/// What the panel's buttons and shortcuts do, for the camera the panel controls.
#[derive(Message, Clone, Debug, PartialEq, Eq)]
pub enum PathTracerAction {
    /// Switch between raster and path traced.
    ToggleMode,
    /// Switch between the progressive and the real-time mode ([`crate::PathTracerMode`]); the
    /// image starts over.
    ToggleRealTime,
    /// Discard the accumulated samples and start over.
    Reset,
    /// Stop or resume tracing, keeping the image.
    TogglePause,
    /// Set the camera's exposure from the image traced so far, so that its log-average
    /// luminance shows as middle grey (0.18).
    AutoExposure,
    /// Write the image: linear f32 EXR of the accumulated radiance (path traced only) and a PNG
    /// of what the camera displays, both named with the sample count (see [`ImageSaved`]).
    SaveImage,
}

/// The outcome of a [`PathTracerAction::SaveImage`].
#[derive(Message, Clone, Debug, PartialEq)]
pub struct ImageSaved {
    /// The camera whose image was saved.
    pub camera: Entity,
    /// The files written, or why nothing was.
    pub result: Result<Vec<PathBuf>, String>,
}

/// The panel's configuration and state.
#[derive(Resource, Clone, Debug)]
pub struct PathTracerUi {
    /// Whether the panel is drawn (H toggles it).
    pub show_panel: bool,
    /// Whether the keyboard shortcuts are active.
    pub key_bindings: bool,
    /// Where saved images go.
    pub save_directory: PathBuf,
    /// Saved files are named `{file_stem}_{samples}spp.exr` / `.png` (`_raster.png` in raster).
    pub file_stem: String,
    /// Further (keys, action) lines for the panel's controls section, such as an app's camera
    /// controller.
    pub help: Vec<(String, String)>,
    /// The last save's outcome, shown in the panel.
    pub status: Option<String>,
}

impl Default for PathTracerUi {
    fn default() -> Self {
        Self {
            show_panel: true,
            key_bindings: true,
            save_directory: PathBuf::from("."),
            file_stem: "render".into(),
            help: Vec::new(),
            status: None,
        }
    }
}

/// Wall-clock progress of the controlled camera's accumulation.
#[derive(Resource, Default)]
struct Progress {
    camera: Option<Entity>,
    resets: u32,
    started: Option<Instant>,
    elapsed: Duration,
    /// Wall-clock seconds per frame, smoothed.
    frame_seconds: f32,
}

impl Plugin for PathTracerUiPlugin {
    fn build(&self, app: &mut App) {
        if !app.is_plugin_added::<RenderDiagnosticsPlugin>() {
            app.add_plugins(RenderDiagnosticsPlugin);
        }
        app.init_resource::<PathTracerUi>()
            .init_resource::<Progress>()
            .add_message::<PathTracerAction>()
            .add_message::<ImageSaved>()
            .add_observer(store_accumulation)
            .add_observer(apply_auto_exposure)
            .add_systems(
                Update,
                (shortcuts, apply_actions, finish_saves, track_progress).chain(),
            );
        if self.panel {
            if !app.is_plugin_added::<EguiPlugin>() {
                app.add_plugins(EguiPlugin::default());
            }
            app.add_systems(EguiPrimaryContextPass, panel::panel);
        }
    }
}

/// The camera the panel controls: the first active camera with a [`PathTracer`].
fn controlled<'a, T>(mut cameras: impl Iterator<Item = (&'a Camera, T)>) -> Option<T> {
    cameras.find(|(c, _)| c.is_active).map(|(_, t)| t)
}

fn shortcuts(
    mut ui: ResMut<PathTracerUi>,
    keys: Option<Res<ButtonInput<KeyCode>>>,
    egui_input: Option<Res<bevy_egui::input::EguiWantsInput>>,
    mut actions: MessageWriter<PathTracerAction>,
) {
    let Some(keys) = keys else { return };
    if !ui.key_bindings || egui_input.is_some_and(|e| e.wants_any_keyboard_input()) {
        return;
    }
    for (key, action) in [
        (KeyCode::Space, PathTracerAction::ToggleMode),
        (KeyCode::KeyT, PathTracerAction::ToggleRealTime),
        (KeyCode::KeyR, PathTracerAction::Reset),
        (KeyCode::KeyP, PathTracerAction::TogglePause),
        (KeyCode::F12, PathTracerAction::SaveImage),
        (KeyCode::KeyX, PathTracerAction::AutoExposure),
    ] {
        if keys.just_pressed(key) {
            actions.write(action);
        }
    }
    if keys.just_pressed(KeyCode::KeyH) {
        ui.show_panel = !ui.show_panel;
    }
}

fn apply_actions(
    mut commands: Commands,
    mut actions: MessageReader<PathTracerAction>,
    mut cameras: Query<(
        &Camera,
        (
            Entity,
            &mut PathTracer,
            Option<&RenderTarget>,
            Has<PendingSave>,
        ),
    )>,
    mut saved: MessageWriter<ImageSaved>,
) {
    for action in actions.read() {
        let Some((entity, mut tracer, target, saving)) = controlled(cameras.iter_mut()) else {
            warn!("path tracer UI: {action:?} ignored, no active camera has a PathTracer");
            continue;
        };
        match action {
            PathTracerAction::ToggleMode => tracer.enabled = !tracer.enabled,
            PathTracerAction::ToggleRealTime => {
                tracer.mode = match tracer.mode {
                    PathTracerMode::Progressive => PathTracerMode::RealTime,
                    PathTracerMode::RealTime => PathTracerMode::Progressive,
                }
            }
            PathTracerAction::Reset => tracer.reset = true,
            PathTracerAction::TogglePause => tracer.paused = !tracer.paused,
            PathTracerAction::AutoExposure if tracer.enabled => {
                commands
                    .entity(entity)
                    .insert((ReadAccumulation, PendingAutoExposure));
            }
            PathTracerAction::AutoExposure => {
                warn!("path tracer UI: auto exposure needs the path-traced image");
            }
            PathTracerAction::SaveImage if saving => {}
            PathTracerAction::SaveImage => {
                let screenshot = match target.cloned().unwrap_or_default() {
                    RenderTarget::Window(WindowRef::Primary) => Screenshot::primary_window(),
                    RenderTarget::Window(WindowRef::Entity(w)) => Screenshot::window(w),
                    RenderTarget::Image(image) => Screenshot::image(image.handle),
                    RenderTarget::TextureView(view) => Screenshot::texture_view(view),
                    RenderTarget::None { .. } => {
                        saved.write(ImageSaved {
                            camera: entity,
                            result: Err("the camera renders to no image".into()),
                        });
                        continue;
                    }
                };
                let traced = tracer.enabled;
                let mut camera = commands.entity(entity);
                camera.insert(PendingSave {
                    traced,
                    exr: None,
                    png: None,
                    frames: 0,
                });
                if traced {
                    camera.insert(ReadAccumulation);
                }
                commands.spawn(screenshot).observe(
                    move |captured: On<ScreenshotCaptured>, mut saves: Query<&mut PendingSave>| {
                        if let Ok(mut save) = saves.get_mut(entity) {
                            save.png = Some(captured.image.clone());
                        }
                    },
                );
            }
        }
    }
}

fn apply_auto_exposure(
    read: On<AccumulationRead>,
    mut commands: Commands,
    pending: Query<(), With<PendingAutoExposure>>,
) {
    if pending.get(read.entity).is_err() {
        return;
    }
    let mut camera = commands.entity(read.entity);
    camera.remove::<PendingAutoExposure>();
    match auto_ev100(&read.image) {
        Some(ev100) => {
            camera.insert(Exposure { ev100 });
        }
        None => warn!("path tracer UI: the image is empty; exposure unchanged"),
    }
}

fn track_progress(
    mut progress: ResMut<Progress>,
    time: Res<Time>,
    cameras: Query<(&Camera, (Entity, &PathTracer, &PathTracerStats))>,
) {
    let dt = time.delta_secs();
    progress.frame_seconds += (dt - progress.frame_seconds) * 0.1;
    let Some((entity, tracer, stats)) = controlled(cameras.iter()) else {
        return;
    };
    let restarted = progress.camera != Some(entity) || progress.resets != stats.resets;
    if restarted || !tracer.enabled || stats.samples == 0 {
        progress.camera = Some(entity);
        progress.resets = stats.resets;
        progress.started = None;
        progress.elapsed = Duration::ZERO;
    }
    if !tracer.enabled || stats.samples == 0 {
        return;
    }
    // The clock starts with the first sample and stops at convergence or pause.
    let started = *progress.started.get_or_insert_with(Instant::now);
    if !stats.converged && !tracer.paused {
        progress.elapsed = started.elapsed();
    }
}
