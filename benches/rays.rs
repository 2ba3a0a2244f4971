//! Ray throughput of the traversal on tray_racing's workload (`bevy_path_tracer::throughput`):
//! 1920×1080, one primary ray per pixel and one cosine-distributed closest-hit ray from every
//! primary hit, timed with GPU timestamps around each dispatch (median after warm-up), rays
//! counted on the GPU.
//!
//! ```text
//! cargo run --release --example rays -- [--scenes tray-cornell,tray-cornell-objects,terrain,cornell-box]
//!     [--size 1920x1080] [--iterations 200] [--warmup 20] [--terrain-res 2048]
//!     [--tray-cornell FILE.obj] [--merge on|off] [--axis-copies on|off] [--json OUT.json]
//!     [--wgsl NAME=FILE ...]
//! ```
//!
//! `--wgsl bvh.wgsl=variant.wgsl` replaces one of the crate's shaders before anything is measured,
//! so that one binary times variants of a shader against each other in one run.
//!
//! `--merge off` traces every instance through its own BVH under the instance tree, instead of
//! merging static single-use instances into one (`PathTracerSceneOptions`, on by default).
//! `--axis-copies off` keeps one copy of the triangles, whose test then permutes each vertex
//! into the ray's axis order (`PathTracerSceneOptions::axis_order_copies`, on by default).
//!
//! Scenes, each with the camera its source uses:
//! - `tray-cornell`: tray_racing's Cornell box with a monkey head (`../shared/scenes/tray-cornell`,
//!   3,968 triangles), eye (0, 1, 2.1) towards (0, 1, 0), vertical fov 90°, its five objects
//!   merged into one mesh, as tray_racing flattens them into one BLAS unless run with `--tlas`.
//! - `tray-cornell-objects`: the same, one mesh (and so one instance) per object.
//! - `terrain`: tray_racing's generated scene (obvhs's `demoscene(2048, 0)`: a 2048² height field,
//!   8.4 M triangles), eye (0, 0, 1.35) towards (0, 0.16, 0.35), fov 17°.
//! - `cornell-box`: this crate's measured Cornell box (`scenes::CornellBox`) with its published
//!   camera.

use bevy::asset::RenderAssetUsages;
use bevy::camera::RenderTarget;
use bevy::mesh::{Indices, PrimitiveTopology};
use bevy::prelude::*;
use bevy_path_tracer::diagnostics::PathTracerDiagnosticsPlugin;
use bevy_path_tracer::diagnostics::throughput::{RayThroughput, ThroughputCamera, measure};
use bevy_path_tracer::offline::{headless_app_with, image_target, render};
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::scenes::CornellBox;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

#[path = "support/on_off.rs"]
mod on_off;
use on_off::on_off;
#[path = "support/shader_override.rs"]
mod shader_override;

struct Options {
    scenes: Vec<String>,
    size: UVec2,
    iterations: u32,
    warmup: u32,
    terrain_res: usize,
    tray_cornell: PathBuf,
    json: Option<PathBuf>,
    merge: bool,
    axis_copies: bool,
    wgsl: Vec<(String, PathBuf)>,
}

fn parse() -> Result<Options, String> {
    let mut o = Options {
        scenes: vec![
            "tray-cornell".into(),
            "tray-cornell-objects".into(),
            "terrain".into(),
            "cornell-box".into(),
        ],
        size: UVec2::new(1920, 1080),
        iterations: 200,
        warmup: 20,
        terrain_res: 2048,
        tray_cornell: PathBuf::from("../shared/scenes/tray-cornell/cornell_box.obj"),
        json: None,
        merge: true,
        axis_copies: true,
        wgsl: Vec::new(),
    };
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let value = args.next().ok_or(format!("{arg} needs a value"))?;
        let number = |v: &str| {
            v.parse::<u32>()
                .map_err(|_| format!("{arg}: {v:?} is not a number"))
        };
        match arg.as_str() {
            "--scenes" => o.scenes = value.split(',').map(str::to_owned).collect(),
            "--size" => {
                let (w, h) = value.split_once('x').ok_or("--size takes WxH")?;
                o.size = UVec2::new(number(w)?, number(h)?);
            }
            "--iterations" => o.iterations = number(&value)?,
            "--warmup" => o.warmup = number(&value)?,
            "--terrain-res" => o.terrain_res = number(&value)? as usize,
            "--tray-cornell" => o.tray_cornell = value.into(),
            "--json" => o.json = Some(value.into()),
            "--wgsl" => o.wgsl.push(shader_override::parse(&value)?),
            "--merge" => o.merge = on_off(&arg, &value)?,
            "--axis-copies" => o.axis_copies = on_off(&arg, &value)?,
            other => return Err(format!("unknown option {other}")),
        }
    }
    Ok(o)
}

fn mesh(positions: Vec<[f32; 3]>, indices: Vec<u32>) -> Mesh {
    let mut mesh = Mesh::new(
        PrimitiveTopology::TriangleList,
        RenderAssetUsages::default(),
    );
    mesh.insert_attribute(Mesh::ATTRIBUTE_POSITION, positions);
    mesh.insert_indices(Indices::U32(indices));
    mesh.compute_smooth_normals();
    mesh
}

/// tray_racing's OBJ, one mesh per object, or all in one when `merged`.
fn tray_cornell(path: &PathBuf, merged: bool) -> Result<Vec<Mesh>, String> {
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..default()
    };
    let (models, _) =
        tobj::load_obj(path, &options).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut parts: Vec<(Vec<[f32; 3]>, Vec<u32>)> = Vec::new();
    for m in models {
        let positions: Vec<[f32; 3]> = m
            .mesh
            .positions
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        match parts.last_mut() {
            Some((p, i)) if merged => {
                let base = p.len() as u32;
                p.extend(positions);
                i.extend(m.mesh.indices.iter().map(|&k| base + k));
            }
            _ => parts.push((positions, m.mesh.indices)),
        }
    }
    Ok(parts.into_iter().map(|(p, i)| mesh(p, i)).collect())
}

/// obvhs's `demoscene`, indexed: its triangles come cell by cell, (v00, v01, v10) then
/// (v10, v01, v11), so the grid's vertices can be read back from them without a search.
fn terrain(res: usize) -> Mesh {
    let tris = obvhs::test_util::geometry::demoscene(res, 0);
    let n = res + 1;
    let mut positions = vec![[0.0f32; 3]; n * n];
    let at = |v: obvhs_glam::Vec3A| [v.x, v.y, v.z];
    for z in 0..res {
        for x in 0..res {
            let (a, b) = (&tris[2 * (z * res + x)], &tris[2 * (z * res + x) + 1]);
            positions[z * n + x] = at(a.v0);
            positions[z * n + x + 1] = at(a.v2);
            positions[(z + 1) * n + x] = at(a.v1);
            positions[(z + 1) * n + x + 1] = at(b.v2);
        }
    }
    let mut indices = Vec::with_capacity(6 * res * res);
    for z in 0..res {
        for x in 0..res {
            let v00 = (z * n + x) as u32;
            let (v10, v01, v11) = (v00 + 1, v00 + n as u32, v00 + n as u32 + 1);
            indices.extend([v00, v01, v10, v10, v01, v11]);
        }
    }
    mesh(positions, indices)
}

fn run_scene(name: &str, o: &Options) -> Result<(RayThroughput, PathTracerStats), String> {
    let started = Instant::now();
    let (meshes, camera): (Vec<Mesh>, ThroughputCamera) = match name {
        "tray-cornell" | "tray-cornell-objects" => (
            tray_cornell(&o.tray_cornell, name == "tray-cornell")?,
            ThroughputCamera {
                eye: Vec3::new(0.0, 1.0, 2.1),
                look_at: Vec3::new(0.0, 1.0, 0.0),
                up: Vec3::Y,
                vertical_fov: 90f32.to_radians(),
            },
        ),
        "terrain" => (
            vec![terrain(o.terrain_res)],
            ThroughputCamera {
                eye: Vec3::new(0.0, 0.0, 1.35),
                look_at: Vec3::new(0.0, 0.16, 0.35),
                up: Vec3::Y,
                vertical_fov: 17f32.to_radians(),
            },
        ),
        "cornell-box" => {
            let t = CornellBox::camera_transform();
            (
                Vec::new(),
                ThroughputCamera {
                    eye: t.translation,
                    look_at: t.translation + t.forward().as_vec3(),
                    up: Vec3::Y,
                    vertical_fov: CornellBox::FOV_Y_DEGREES.to_radians(),
                },
            )
        }
        other => return Err(format!("unknown scene {other}")),
    };
    eprintln!(
        "rays: {name}: scene made in {:.1} s",
        started.elapsed().as_secs_f32()
    );

    let mut app = headless_app_with(PathTracerDiagnosticsPlugin);
    shader_override::apply(&mut app, &o.wgsl)?;
    app.insert_resource(PathTracerSceneOptions {
        merge_static_instances: o.merge,
        axis_order_copies: o.axis_copies,
    });
    let world = app.world_mut();
    if name == "cornell-box" {
        CornellBox::spawn_in(world);
    }
    let material = world
        .resource_mut::<Assets<StandardMaterial>>()
        .add(StandardMaterial::default());
    for m in meshes {
        let handle = world.resource_mut::<Assets<Mesh>>().add(m);
        world.spawn((Mesh3d(handle), MeshMaterial3d(material.clone())));
    }
    // A small traced view makes the tracer upload the scene; the benchmark draws its own rays.
    let target = image_target(&mut app, UVec2::splat(16));
    let view = app
        .world_mut()
        .spawn((
            Camera3d::default(),
            RenderTarget::Image(target.into()),
            Transform::from_translation(camera.eye).looking_at(camera.look_at, Vec3::Y),
            PathTracer {
                max_samples: 1,
                ..default()
            },
        ))
        .id();
    render(&mut app, view, 1).map_err(|e| e.to_string())?;
    let stats = app.world().get::<PathTracerStats>(view).unwrap().clone();
    let r =
        measure(&mut app, &camera, o.size, o.warmup, o.iterations).map_err(|e| e.to_string())?;
    Ok((r, stats))
}

fn main() {
    let o = parse().unwrap_or_else(|e| {
        eprintln!("rays: {e}");
        std::process::exit(2)
    });
    let mut table = String::new();
    let mut json = String::from("[\n");
    let mut adapter = String::new();
    for name in &o.scenes {
        let (r, stats) = run_scene(name, &o).unwrap_or_else(|e| {
            eprintln!("rays: {name}: {e}");
            std::process::exit(1)
        });
        adapter = r.adapter.clone();
        let g = |d: &bevy_path_tracer::diagnostics::throughput::DispatchTiming| {
            d.rays_per_second() * 1e-9
        };
        writeln!(
            table,
            "| {name} | {} | {} ({}) | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
            stats.triangles,
            stats.instances,
            stats.merged_instances,
            stats.blas_build_seconds,
            r.primary.rays as f64 * 1e-6,
            r.secondary.rays as f64 * 1e-6,
            g(&r.primary),
            g(&r.secondary),
            r.combined.median_seconds * 1e3,
            r.combined.min_seconds * 1e3,
            g(&r.combined),
        )
        .unwrap();
        let d = |d: &bevy_path_tracer::diagnostics::throughput::DispatchTiming| {
            format!(
                "{{\"rays\": {}, \"median_s\": {:.9}, \"min_s\": {:.9}, \"max_s\": {:.9}}}",
                d.rays, d.median_seconds, d.min_seconds, d.max_seconds
            )
        };
        writeln!(
            json,
            "  {{\"scene\": {name:?}, \"triangles\": {}, \"instances\": {}, \"merged\": {}, \"blas_build_s\": {}, \"size\": [{}, {}], \"iterations\": {}, \"timestamps\": {}, \"adapter\": {:?},\n   \"primary\": {}, \"secondary\": {}, \"combined\": {}}},",
            stats.triangles, stats.instances, stats.merged_instances, stats.blas_build_seconds,
            r.size.x, r.size.y, o.iterations, r.timestamps, r.adapter, d(&r.primary), d(&r.secondary), d(&r.combined)
        )
        .unwrap();
    }
    if json.ends_with(",\n") {
        json.truncate(json.len() - 2);
    }
    json.push_str("\n]\n");
    if let Some(path) = &o.json {
        std::fs::write(path, &json).unwrap_or_else(|e| eprintln!("rays: {}: {e}", path.display()));
    }
    println!(
        "rays on {adapter}, {}x{}, median of {} after {} warm-up",
        o.size.x, o.size.y, o.iterations, o.warmup
    );
    println!(
        "| scene | triangles | instances (merged) | BLAS build s | primary M rays | secondary M rays | primary G rays/s | secondary G rays/s | combined ms | min ms | combined G rays/s |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    print!("{table}");
}
