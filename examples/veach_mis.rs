//! Veach's multiple-importance-sampling scene (`scenes::VeachMis`): four plates from nearly
//! mirror to glossy reflecting four lights from tiny and bright to large and dim. Light
//! sampling alone is noisy on the sharp plates, BSDF sampling alone on the small lights; MIS
//! is clean everywhere.
//!
//! Space toggles raster ⇄ path traced, R restarts accumulation, L cycles the light-sampling
//! strategy (MIS, lights only, BSDF only). `--screenshot FILE --samples N` saves the window
//! once N samples have accumulated, then exits.

#[path = "support/mod.rs"]
mod support;

use bevy::prelude::*;
use bevy_path_tracer::prelude::*;

fn main() {
    support::app(support::scenes::DemoScene::VeachMis, false)
        .add_systems(Update, cycle_strategy)
        .run();
}

fn cycle_strategy(keys: Res<ButtonInput<KeyCode>>, mut tracers: Query<&mut PathTracer>) {
    if !keys.just_pressed(KeyCode::KeyL) {
        return;
    }
    for mut tracer in &mut tracers {
        tracer.light_sampling = match tracer.light_sampling {
            LightSampling::Mis => LightSampling::Lights,
            LightSampling::Lights => LightSampling::Bsdf,
            LightSampling::Bsdf => LightSampling::Mis,
        };
        info!("light sampling: {:?}", tracer.light_sampling);
    }
}
