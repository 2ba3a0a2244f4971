//! Opening glTF files from anywhere on disk, with errors a person can act on, and framing what
//! they contain.

use bevy::asset::{LoadState, RecursiveDependencyLoadState};
use bevy::camera::primitives::Aabb;
use bevy::gltf::Gltf;
use bevy::world_serialization::WorldAsset;
use bevy::prelude::*;
use std::fmt;
use std::path::{Path, PathBuf};

/// Why a scene file cannot be shown.
#[derive(Clone, Debug, PartialEq)]
pub enum SceneFileError {
    /// Nothing exists at the path.
    Missing(PathBuf),
    /// The path is a directory or another non-file.
    NotAFile(PathBuf),
    /// The file is not `.gltf` or `.glb`.
    NotGltf(PathBuf),
    /// Bevy's glTF loader (or the loader of a file it refers to) rejected it.
    Load { path: PathBuf, reason: String },
}

impl fmt::Display for SceneFileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Missing(p) => write!(f, "{}: no such file", p.display()),
            Self::NotAFile(p) => write!(f, "{}: not a file", p.display()),
            Self::NotGltf(p) => write!(f, "{}: not a glTF file (.gltf or .glb)", p.display()),
            Self::Load { path, reason } => write!(f, "{}: {reason}", path.display()),
        }
    }
}

impl std::error::Error for SceneFileError {}

/// The absolute path of a glTF file that exists, or why `path` is not one.
pub fn check_scene_path(path: &Path) -> Result<PathBuf, SceneFileError> {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let meta = std::fs::metadata(&absolute).map_err(|_| SceneFileError::Missing(path.into()))?;
    if !meta.is_file() {
        return Err(SceneFileError::NotAFile(path.into()));
    }
    let gltf = absolute
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("gltf") || e.eq_ignore_ascii_case("glb"));
    if !gltf {
        return Err(SceneFileError::NotGltf(path.into()));
    }
    Ok(absolute)
}

/// Starts loading the glTF file at `path`, which may lie outside the app's asset folder. The
/// app's `AssetPlugin` must allow that with `UnapprovedPathMode::Deny` (as
/// [`offline::headless_plugins`](crate::offline::headless_plugins) sets) or `Allow`.
pub fn load_scene(assets: &AssetServer, path: &Path) -> Result<Handle<Gltf>, SceneFileError> {
    let path = check_scene_path(path)?;
    Ok(assets
        .load_builder()
        .override_unapproved()
        .load(path.to_string_lossy().into_owned()))
}

/// Whether a file started with [`load_scene`] is ready (with everything it refers to), still
/// loading (`Ok(false)`), or failed.
pub fn scene_load_state(
    assets: &AssetServer,
    handle: &Handle<Gltf>,
) -> Result<bool, SceneFileError> {
    let path = || {
        handle
            .path()
            .map_or_else(PathBuf::new, |p| p.path().to_path_buf())
    };
    if let Some(LoadState::Failed(e)) = assets.get_load_state(handle.id()) {
        return Err(SceneFileError::Load {
            path: path(),
            reason: e.to_string(),
        });
    }
    match assets.get_recursive_dependency_load_state(handle.id()) {
        Some(RecursiveDependencyLoadState::Loaded) => Ok(true),
        Some(RecursiveDependencyLoadState::Failed(e)) => Err(SceneFileError::Load {
            path: path(),
            reason: e.to_string(),
        }),
        _ => Ok(false),
    }
}

/// The scene to spawn from a loaded glTF: its default scene, else its first.
pub fn main_scene(gltf: &Gltf) -> Option<Handle<WorldAsset>> {
    gltf.default_scene
        .clone()
        .or_else(|| gltf.scenes.first().cloned())
}

/// The world-space bounding box of every mesh entity with a computed `Aabb`, as (min, max).
pub fn world_bounds<'a>(
    meshes: impl IntoIterator<Item = (&'a Aabb, &'a GlobalTransform)>,
) -> Option<(Vec3, Vec3)> {
    let mut bounds: Option<(Vec3, Vec3)> = None;
    for (aabb, transform) in meshes {
        let (center, half) = (Vec3::from(aabb.center), Vec3::from(aabb.half_extents));
        for i in 0..8 {
            let corner = center
                + half
                    * Vec3::new(
                        if i & 1 == 0 { -1.0 } else { 1.0 },
                        if i & 2 == 0 { -1.0 } else { 1.0 },
                        if i & 4 == 0 { -1.0 } else { 1.0 },
                    );
            let p = transform.transform_point(corner);
            if !p.is_finite() {
                continue;
            }
            bounds = Some(match bounds {
                Some((lo, hi)) => (lo.min(p), hi.max(p)),
                None => (p, p),
            });
        }
    }
    bounds
}

/// A camera transform that frames the box `(min, max)` for a vertical field of view `fov_y`:
/// looking at its centre from the front (+Z) and a little above, far enough back that the
/// bounding sphere fits.
pub fn framing_transform(min: Vec3, max: Vec3, fov_y: f32) -> Transform {
    let center = (min + max) * 0.5;
    let radius = ((max - min).length() * 0.5).max(1e-3);
    let distance = radius / (fov_y * 0.5).sin().max(1e-3);
    let direction = Vec3::new(0.0, 0.35, 1.0).normalize();
    Transform::from_translation(center + direction * distance).looking_at(center, Vec3::Y)
}
