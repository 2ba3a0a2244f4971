//! `--wgsl NAME=FILE` for the benchmarks: replaces one of the crate's embedded shaders (for
//! example `bvh.wgsl`) with the text of FILE before anything is measured, so that variants of a
//! shader can be timed against each other by one binary in one run on the same GPU.

use bevy::prelude::*;
use bevy::shader::Shader;
use std::path::PathBuf;

/// Parses `NAME=FILE`.
pub fn parse(value: &str) -> Result<(String, PathBuf), String> {
    let (name, file) = value
        .split_once('=')
        .ok_or(format!("--wgsl takes NAME=FILE, not {value:?}"))?;
    Ok((name.to_owned(), file.into()))
}

/// Waits for each named embedded shader to load, then replaces it. Bevy's pipeline cache
/// recompiles every pipeline that uses or imports it, as on a hot reload.
pub fn apply(app: &mut App, overrides: &[(String, PathBuf)]) -> Result<(), String> {
    for (name, file) in overrides {
        let text = std::fs::read_to_string(file)
            .map_err(|e| format!("--wgsl {name}: cannot read {}: {e}", file.display()))?;
        let path = format!("embedded://bevy_path_tracer/shaders/{name}");
        let handle: Handle<Shader> = app.world().resource::<AssetServer>().load(path.clone());
        let mut frames = 0;
        while !app.world().resource::<AssetServer>().is_loaded(&handle) {
            if frames == 1000 {
                return Err(format!("--wgsl {name}: no embedded shader {path} loaded"));
            }
            app.update();
            frames += 1;
        }
        app.world_mut()
            .resource_mut::<Assets<Shader>>()
            .insert(&handle, Shader::from_wgsl(text, path))
            .map_err(|e| format!("--wgsl {name}: {e}"))?;
        eprintln!("--wgsl: {name} replaced by {}", file.display());
        // The replacement must outlive the app's use of it.
        std::mem::forget(handle);
    }
    Ok(())
}
