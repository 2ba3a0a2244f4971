//! Every entry-point shader composes with naga_oil, as Bevy composes it, and validates with
//! naga: a broken import or a type error fails here in milliseconds, with the compiler's message,
//! before any GPU test runs.

use bevy_path_tracer::scene::gpu::{InstanceLevel, SceneFeatures};
use naga_oil::compose::{
    ComposableModuleDescriptor, Composer, NagaModuleDescriptor, ShaderDefValue,
};
use std::collections::HashMap;

/// Libraries in dependency order (a library must be added after those it imports).
const LIBRARIES: &[&str] = &[
    "types",
    "rng",
    "sampling",
    "scene_bindings",
    "bsdf",
    "textures",
    "bvh",
    "surface",
    "lights",
    "environment",
    "path",
];
const ENTRY_POINTS: &[&str] = &[
    "path_trace",
    "wavefront",
    "ray_cast",
    "ray_bench",
    "resolve",
    "bsdf_probe",
    "kernel_times",
];

fn source(name: &str) -> (String, String) {
    let path = format!("{}/src/shaders/{name}.wgsl", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    (path, text)
}

/// Composes and validates every entry point with the shader defs of `features`.
fn compose_all(features: SceneFeatures) {
    let shader_defs: HashMap<String, ShaderDefValue> = features
        .shader_defs()
        .into_iter()
        .map(|d| match d {
            bevy::shader::ShaderDefVal::Bool(name, v) => (name, ShaderDefValue::Bool(v)),
            bevy::shader::ShaderDefVal::UInt(name, v) => (name, ShaderDefValue::UInt(v)),
            other => panic!("unexpected shader def {other:?}"),
        })
        .collect();
    let mut composer = Composer::default();
    for name in LIBRARIES {
        let (path, text) = source(name);
        let added = composer.add_composable_module(ComposableModuleDescriptor {
            source: &text,
            file_path: &path,
            ..Default::default()
        });
        if let Err(e) = added {
            panic!("{}", e.emit_to_string(&composer));
        }
    }
    // The FullscreenShader vertex stage is Bevy's; the resolve shader only needs its output.
    // The resolve shader is both a fragment stage and, with `RESOLVE_TO_STORAGE`, a compute one;
    // the ray benchmark is compiled with and without its ray counters.
    let variants = ENTRY_POINTS.iter().map(|&name| (name, None)).chain([
        ("resolve", Some("RESOLVE_TO_STORAGE")),
        ("ray_bench", Some("COUNT_RAYS")),
    ]);
    for (name, def) in variants {
        let (path, text) = source(name);
        let mut shader_defs = shader_defs.clone();
        // The wavefront kernels compile the shared path code with its shadow-ray queue.
        if name == "wavefront" {
            shader_defs.insert("WAVEFRONT".into(), ShaderDefValue::Bool(true));
        }
        if let Some(def) = def {
            shader_defs.insert(def.into(), ShaderDefValue::Bool(true));
        }
        let module = composer
            .make_naga_module(NagaModuleDescriptor {
                source: &text,
                file_path: &path,
                shader_defs,
                ..Default::default()
            })
            .unwrap_or_else(|e| panic!("{features:?}: {}", e.emit_to_string(&composer)));
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::default(),
        )
        .validate(&module)
        .unwrap_or_else(|e| panic!("{name} ({def:?}) with {features:?}: {e:?}"));
    }
}

#[test]
fn every_shader_composes_and_validates_with_every_feature_set() {
    for bits in 0..32u32 {
        let on = |b: u32| bits & (1 << b) != 0;
        compose_all(SceneFeatures {
            alpha: on(0),
            culling: on(1),
            textures: on(2),
            normal_maps: on(3),
            transmission: on(4),
            ..SceneFeatures::default()
        });
    }
    // One instance, without the instance tree, with and without hit filters, in world space or
    // not.
    for alpha in [false, true] {
        for instances in [InstanceLevel::Single, InstanceLevel::SingleWorldSpace] {
            compose_all(SceneFeatures {
                alpha,
                instances,
                ..SceneFeatures::default()
            });
        }
    }
    // Triangles in every axis order, with the hit filters that read them as they are.
    for (alpha, culling) in [(false, false), (true, true)] {
        for instances in [InstanceLevel::Tree, InstanceLevel::SingleWorldSpace] {
            compose_all(SceneFeatures {
                alpha,
                culling,
                instances,
                axis_order_copies: true,
                ..SceneFeatures::default()
            });
        }
    }
    // Every stack size a scene can ask for.
    for &blas in &bevy_path_tracer::scene::gpu::STACK_SIZES {
        compose_all(SceneFeatures::default().with_stacks(blas as usize, blas as usize));
    }
}

#[test]
fn every_shader_file_is_listed() {
    let dir = format!("{}/src/shaders", env!("CARGO_MANIFEST_DIR"));
    let mut on_disk: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            e.unwrap()
                .file_name()
                .to_string_lossy()
                .trim_end_matches(".wgsl")
                .to_string()
        })
        .collect();
    on_disk.sort();
    let mut listed: Vec<String> = LIBRARIES
        .iter()
        .chain(ENTRY_POINTS)
        .map(|s| s.to_string())
        .collect();
    listed.sort();
    assert_eq!(on_disk, listed);
}
