//! What every demo shares: the raster ⇄ path traced toggle, the window title with the samples
//! so far, stand-ins that only the raster view shows, and `--screenshot FILE --samples N`.

use bevy::light::GlobalAmbientLight;
use bevy::prelude::*;
use bevy::render::view::screenshot::{Screenshot, save_to_disk};
use bevy_path_tracer::prelude::*;

/// Lights that make the raster view resemble the traced one where raster cannot do what the
/// tracer does (area lights, sky light). Shown only while the view is raster.
#[derive(Component)]
pub struct RasterStandIn;

/// Bevy's ambient light used as a raster stand-in for sky light; zero while path tracing, where
/// the environment itself lights the scene.
#[derive(Resource, Clone, Copy)]
pub struct RasterAmbient(pub f32);

/// Demo controls: Space toggles raster ⇄ path traced, R restarts accumulation.
pub struct DemoPlugin {
    pub title: &'static str,
}

#[derive(Resource)]
struct Demo {
    title: &'static str,
    screenshot: Option<String>,
    samples: u32,
    taken: bool,
}

/// Parses `--screenshot FILE --samples N` (and nothing else) and returns the sample count
/// the camera should stop at.
fn parse_args() -> (Option<String>, u32) {
    let mut args = std::env::args().skip(1);
    let (mut screenshot, mut samples) = (None, 1024);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--screenshot" => screenshot = args.next(),
            "--samples" => samples = args.next().and_then(|s| s.parse().ok()).unwrap_or(samples),
            other => {
                eprintln!("unknown argument {other}; use --screenshot FILE --samples N");
                std::process::exit(2);
            }
        }
    }
    (screenshot, samples)
}

impl Plugin for DemoPlugin {
    fn build(&self, app: &mut App) {
        let (screenshot, samples) = parse_args();
        app.insert_resource(Demo {
            title: self.title,
            screenshot,
            samples,
            taken: false,
        })
        .add_systems(PostStartup, apply_sample_limit)
        .add_systems(Update, (toggle, show_samples, screenshot_when_done));
    }
}

fn apply_sample_limit(demo: Res<Demo>, mut tracers: Query<&mut PathTracer>) {
    for mut tracer in &mut tracers {
        tracer.max_samples = demo.samples.max(1);
    }
}

fn toggle(
    keys: Res<ButtonInput<KeyCode>>,
    mut tracers: Query<&mut PathTracer>,
    mut stand_ins: Query<&mut Visibility, With<RasterStandIn>>,
    raster_ambient: Option<Res<RasterAmbient>>,
    mut ambient: ResMut<GlobalAmbientLight>,
) {
    for mut tracer in &mut tracers {
        if keys.just_pressed(KeyCode::Space) {
            tracer.enabled = !tracer.enabled;
        }
        if keys.just_pressed(KeyCode::KeyR) {
            tracer.reset = true;
        }
        let wanted = if tracer.enabled {
            Visibility::Hidden
        } else {
            Visibility::Visible
        };
        for mut visibility in &mut stand_ins {
            visibility.set_if_neq(wanted);
        }
        if let Some(raster_ambient) = &raster_ambient {
            let brightness = if tracer.enabled {
                0.0
            } else {
                raster_ambient.0
            };
            if ambient.brightness != brightness {
                ambient.brightness = brightness;
            }
        }
    }
}

fn show_samples(
    demo: Res<Demo>,
    cameras: Query<(&PathTracer, &PathTracerStats)>,
    mut windows: Query<&mut Window>,
) {
    let (Ok((tracer, stats)), Ok(mut window)) = (cameras.single(), windows.single_mut()) else {
        return;
    };
    let title = if tracer.enabled {
        format!(
            "{}: path traced, {} spp (Space: raster, R: restart)",
            demo.title, stats.samples
        )
    } else {
        format!("{}: raster (Space: path traced)", demo.title)
    };
    if window.title != title {
        window.title = title;
    }
}

fn screenshot_when_done(
    mut commands: Commands,
    mut demo: ResMut<Demo>,
    cameras: Query<&PathTracerStats>,
    mut frames_since: Local<u32>,
    mut exit: MessageWriter<AppExit>,
) {
    let Some(path) = demo.screenshot.clone() else {
        return;
    };
    if demo.taken {
        // Give the capture a few frames to be read back and written.
        *frames_since += 1;
        if *frames_since > 10 {
            exit.write(AppExit::Success);
        }
        return;
    }
    if cameras.single().is_ok_and(|s| s.converged) {
        commands
            .spawn(Screenshot::primary_window())
            .observe(save_to_disk(path));
        demo.taken = true;
    }
}
