//! Opening glTF files from anywhere on disk, with errors a person can act on, and framing what
//! they contain.

use bevy::asset::{LoadState, RecursiveDependencyLoadState};
use bevy::gltf::Gltf;
use bevy::prelude::*;
use bevy::world_serialization::WorldAsset;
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
    Load {
        /// The file.
        path: PathBuf,
        /// The loader's message (its first line: no backtrace).
        reason: String,
    },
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
/// app's `AssetPlugin` must allow that with `UnapprovedPathMode::Allow` (as
/// [`offline::headless_plugins`](crate::offline::headless_plugins) sets): the glTF loader asks
/// for the file's textures itself, and Bevy 0.19 panics in the loader when `Deny` refuses them.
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
            reason: first_line(&e.to_string()),
        });
    }
    match assets.get_recursive_dependency_load_state(handle.id()) {
        Some(RecursiveDependencyLoadState::Loaded) => Ok(true),
        Some(RecursiveDependencyLoadState::Failed(e)) => Err(SceneFileError::Load {
            path: path(),
            reason: first_line(&e.to_string()),
        }),
        _ => Ok(false),
    }
}

/// The message of a load error without the backtrace Bevy appends when `RUST_BACKTRACE` is set.
fn first_line(message: &str) -> String {
    message
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .unwrap_or("unknown error")
        .to_string()
}

/// The scene to spawn from a loaded glTF: its default scene, else its first.
pub fn main_scene(gltf: &Gltf) -> Option<Handle<WorldAsset>> {
    gltf.default_scene
        .clone()
        .or_else(|| gltf.scenes.first().cloned())
}

/// The perspective cameras under `root`, in depth-first node order (the order the glTF file
/// lists them in its node tree; the first is the one Bevy's loader makes active).
pub(crate) fn scene_cameras(world: &World, root: Entity) -> Vec<Entity> {
    let mut found = Vec::new();
    let mut stack = vec![root];
    while let Some(entity) = stack.pop() {
        let e = world.entity(entity);
        if e.contains::<Camera>()
            && matches!(e.get::<Projection>(), Some(Projection::Perspective(_)))
        {
            found.push(entity);
        }
        if let Some(children) = e.get::<Children>() {
            stack.extend(children.iter().rev());
        }
    }
    found
}

/// The world-space bounding box of every vertex of every mesh entity under `root`.
pub fn vertex_bounds(world: &World, root: Entity) -> Option<(Vec3, Vec3)> {
    let meshes = world.resource::<Assets<Mesh>>();
    let mut bounds: Option<(Vec3, Vec3)> = None;
    let mut stack = vec![root];
    while let Some(entity) = stack.pop() {
        let e = world.entity(entity);
        if let (Some(mesh), Some(transform)) = (e.get::<Mesh3d>(), e.get::<GlobalTransform>())
            && let Some(positions) = meshes
                .get(&mesh.0)
                .and_then(|m| m.attribute(Mesh::ATTRIBUTE_POSITION))
                .and_then(|a| a.as_float3())
        {
            for p in positions {
                let p = transform.transform_point(Vec3::from(*p));
                if p.is_finite() {
                    bounds = Some(bounds.map_or((p, p), |(lo, hi)| (lo.min(p), hi.max(p))));
                }
            }
        }
        if let Some(children) = e.get::<Children>() {
            stack.extend(children.iter());
        }
    }
    bounds
}

/// Vertical field of view of [`fallback_camera`].
pub const FALLBACK_FOV_Y: f32 = std::f32::consts::FRAC_PI_4;

/// The camera for a file without one: looking down −Z (+Y up) with a 45° vertical field of
/// view, placed so the front face of the bounding box `(min, max)` (its x–y extent at
/// z = max.z) exactly fills an image of aspect `width / height`; near plane at 1 % of that
/// distance. `tools/reference` uses the same rule, so both renderers see the same view.
pub fn fallback_camera(min: Vec3, max: Vec3, aspect: f32) -> (Transform, Projection) {
    let center = (min + max) * 0.5;
    let half = (max - min) * 0.5;
    let t = (FALLBACK_FOV_Y * 0.5).tan();
    let distance = (half.y / t).max(half.x / (t * aspect)).max(1e-3);
    let transform = Transform::from_xyz(center.x, center.y, max.z + distance);
    let projection = Projection::Perspective(PerspectiveProjection {
        fov: FALLBACK_FOV_Y,
        near: 0.01 * distance,
        aspect_ratio: aspect,
        ..default()
    });
    (transform, projection)
}

/// Where a render's camera came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraSource {
    /// The file's perspective camera of this index (see [`scene_cameras`]).
    File(usize),
    /// [`fallback_camera`]: the file has no camera.
    Fallback,
}

/// The view to render a spawned glTF scene from: its camera `index` (default 0) if it has
/// cameras, else [`fallback_camera`] for `aspect`. The file's own cameras are switched off, so
/// only the caller's camera renders. Fails if `index` names a camera the file lacks, or the
/// scene has neither cameras nor vertices.
pub fn scene_view(
    world: &mut World,
    root: Entity,
    index: Option<usize>,
    aspect: f32,
) -> Result<(Transform, Projection, CameraSource), String> {
    let cameras = scene_cameras(world, root);
    for &camera in &cameras {
        if let Some(mut c) = world.get_mut::<Camera>(camera) {
            c.is_active = false;
        }
    }
    if cameras.is_empty() {
        if let Some(k) = index.filter(|&k| k > 0) {
            return Err(format!("camera {k} asked for, but the file has no cameras"));
        }
        let (min, max) =
            vertex_bounds(world, root).ok_or("the scene has no cameras and no vertices")?;
        let (t, p) = fallback_camera(min, max, aspect);
        return Ok((t, p, CameraSource::Fallback));
    }
    let k = index.unwrap_or(0);
    let Some(&camera) = cameras.get(k) else {
        return Err(format!(
            "camera {k} asked for, but the file has {} (0 to {})",
            cameras.len(),
            cameras.len() - 1
        ));
    };
    let e = world.entity(camera);
    let global = e.get::<GlobalTransform>().copied().unwrap_or_default();
    let (_, rotation, translation) = global.to_scale_rotation_translation();
    let mut projection = e.get::<Projection>().cloned().unwrap_or_default();
    if let Projection::Perspective(p) = &mut projection {
        p.aspect_ratio = aspect;
    }
    Ok((
        Transform::from_translation(translation).with_rotation(rotation),
        projection,
        CameraSource::File(k),
    ))
}
