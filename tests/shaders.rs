//! Every entry-point shader composes with naga_oil, as Bevy composes it, and validates with
//! naga: a broken import or a type error fails here in milliseconds, with the compiler's message,
//! before any GPU test runs.

use bevy_path_tracer::testing::{InstanceLevel, SceneFeatures};
use naga_oil::compose::{
    ComposableModuleDescriptor, Composer, NagaModuleDescriptor, ShaderDefValue,
};
use std::collections::HashMap;

/// Libraries in dependency order (a library must be added after those it imports), after
/// Bevy's `bevy_render::maths`.
const LIBRARIES: &[&str] = &[
    "types",
    "maths",
    "camera",
    "rng",
    "sampling",
    "scene_bindings",
    "bsdf",
    "guides",
    "textures",
    "bvh",
    "surface",
    "lights",
    "environment",
    "path",
    "diagnostics/types",
    "denoise/denoise",
];
const ENTRY_POINTS: &[&str] = &[
    "path_trace",
    "wavefront",
    "resolve",
    "diagnostics/ray_cast",
    "diagnostics/ray_bench",
    "diagnostics/bsdf_probe",
    "diagnostics/kernel_times",
    "denoise/temporal",
    "denoise/variance",
    "denoise/atrous",
    "denoise/taa",
];

/// The product's shaders live in `src/shaders/`, the denoiser's in `src/denoise/shaders/`, the
/// diagnostics' in `src/diagnostics/shaders/`.
fn source(name: &str) -> (String, String) {
    let root = env!("CARGO_MANIFEST_DIR");
    let path = match name.split_once('/') {
        Some((dir, name)) => format!("{root}/src/{dir}/shaders/{name}.wgsl"),
        None => format!("{root}/src/shaders/{name}.wgsl"),
    };
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    (path, text)
}

/// Bevy's WGSL library that ours imports (`bevy_render::maths`), read from the bevy_render
/// source cargo built: the version `Cargo.lock` names, in cargo's registry.
fn bevy_maths() -> (String, String) {
    static MATHS: std::sync::OnceLock<(String, String)> = std::sync::OnceLock::new();
    MATHS.get_or_init(read_bevy_maths).clone()
}

fn read_bevy_maths() -> (String, String) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let lock = std::fs::read_to_string(root.join("Cargo.lock")).expect("Cargo.lock");
    let version = lock
        .split("[[package]]")
        .find(|p| p.contains("name = \"bevy_render\"\n"))
        .and_then(|p| p.split("version = \"").nth(1)?.split('"').next())
        .expect("bevy_render in Cargo.lock");
    let cargo_home = std::env::var_os("CARGO_HOME")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::path::PathBuf::from(std::env::var_os("HOME").unwrap()).join(".cargo")
        });
    let registry = cargo_home.join("registry/src");
    let path = std::fs::read_dir(&registry)
        .unwrap_or_else(|e| panic!("{registry:?}: {e}"))
        .map(|e| {
            e.unwrap()
                .path()
                .join(format!("bevy_render-{version}/src/maths.wgsl"))
        })
        .find(|p| p.is_file())
        .unwrap_or_else(|| panic!("bevy_render {version}'s maths.wgsl under {registry:?}"));
    let text = std::fs::read_to_string(&path).unwrap();
    (path.display().to_string(), text)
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
    let bevy = bevy_maths();
    for (path, text) in std::iter::once(bevy).chain(LIBRARIES.iter().map(|n| source(n))) {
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
    // the ray benchmark is compiled with and without its ray counters; the real-time mode's
    // trace writes guides, its resolve reads the denoised image, and one entry point of the
    // temporal pass is the tile pass.
    let variants = ENTRY_POINTS.iter().map(|&name| (name, None)).chain([
        ("resolve", Some("RESOLVE_TO_STORAGE")),
        ("resolve", Some("DISPLAY_TEXTURE")),
        ("diagnostics/ray_bench", Some("COUNT_RAYS")),
        ("path_trace", Some("GUIDES")),
        ("wavefront", Some("GUIDES")),
        ("denoise/temporal", Some("TILES")),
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
    for &blas in &bevy_path_tracer::testing::STACK_SIZES {
        compose_all(SceneFeatures::default().with_stacks(blas as usize, blas as usize));
    }
}

#[test]
fn every_shader_file_is_listed() {
    let root = env!("CARGO_MANIFEST_DIR");
    let mut on_disk: Vec<String> = [
        ("src/shaders", ""),
        ("src/diagnostics/shaders", "diagnostics/"),
        ("src/denoise/shaders", "denoise/"),
    ]
    .into_iter()
    .flat_map(|(dir, prefix)| {
        std::fs::read_dir(format!("{root}/{dir}"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter_map(|f| Some(format!("{prefix}{}", f.strip_suffix(".wgsl")?)))
            .collect::<Vec<_>>()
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
