//! Saving the controlled camera's image: the accumulated radiance as EXR (path traced only) and
//! the displayed frame as PNG, captured in the same frame.

use super::{ImageSaved, PathTracerUi};
use crate::output::{write_exr, write_png};
use crate::view::readback::{AccumulationRead, RenderedImage};
use bevy::prelude::*;
use std::path::{Path, PathBuf};

/// Frames a save may wait for its two images before it is reported as failed.
const SAVE_TIMEOUT_FRAMES: u32 = 300;

/// A save waiting for its images: the accumulated radiance (if path traced) and the displayed
/// frame, captured in the same frame.
#[derive(Component)]
pub(super) struct PendingSave {
    pub traced: bool,
    pub exr: Option<RenderedImage>,
    pub png: Option<Image>,
    pub frames: u32,
}

pub(super) fn store_accumulation(read: On<AccumulationRead>, mut saves: Query<&mut PendingSave>) {
    if let Ok(mut save) = saves.get_mut(read.entity) {
        save.exr = Some(read.image.clone());
    }
}

/// `stem` in `directory` with `extension`, suffixed `_2`, `_3`… past existing files.
fn unused_path(directory: &Path, stem: &str, extensions: &[&str]) -> PathBuf {
    let free = |base: &str| {
        extensions
            .iter()
            .all(|e| !directory.join(format!("{base}.{e}")).exists())
    };
    let mut base = stem.to_string();
    let mut n = 2;
    while !free(&base) {
        base = format!("{stem}_{n}");
        n += 1;
    }
    directory.join(base)
}

pub(super) fn finish_saves(
    mut commands: Commands,
    mut saves: Query<(Entity, &mut PendingSave)>,
    mut ui: ResMut<PathTracerUi>,
    mut saved: MessageWriter<ImageSaved>,
) {
    for (camera, mut save) in &mut saves {
        save.frames += 1;
        let ready = save.png.is_some() && (save.exr.is_some() || !save.traced);
        if !ready && save.frames <= SAVE_TIMEOUT_FRAMES {
            continue;
        }
        commands.entity(camera).remove::<PendingSave>();
        let result = if !ready {
            Err("the image was not captured (did the camera stop rendering?)".to_string())
        } else {
            write_save(&ui, save.exr.take(), save.png.take().unwrap())
        };
        ui.status = Some(match &result {
            Ok(files) => format!(
                "saved {}",
                files
                    .iter()
                    .map(|f| f.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            Err(e) => format!("save failed: {e}"),
        });
        match &result {
            Ok(_) => info!("path tracer UI: {}", ui.status.as_deref().unwrap_or("")),
            Err(e) => warn!("path tracer UI: saving the image failed: {e}"),
        }
        saved.write(ImageSaved { camera, result });
    }
}

fn write_save(
    ui: &PathTracerUi,
    exr: Option<RenderedImage>,
    png: Image,
) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(&ui.save_directory)
        .map_err(|e| format!("creating {}: {e}", ui.save_directory.display()))?;
    let stem = match &exr {
        Some(image) => format!("{}_{:05}spp", ui.file_stem, image.samples),
        None => format!("{}_raster", ui.file_stem),
    };
    let base = unused_path(&ui.save_directory, &stem, &["exr", "png"]);
    let mut files = Vec::new();
    if let Some(image) = &exr {
        let path = base.with_extension("exr");
        write_exr(&path, image).map_err(|e| e.to_string())?;
        files.push(path);
    }
    let path = base.with_extension("png");
    write_png(&path, png).map_err(|e| e.to_string())?;
    files.push(path);
    Ok(files)
}
