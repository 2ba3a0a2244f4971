//! Every entry-point shader composes with naga_oil, as Bevy composes it, and validates with
//! naga: a broken import or a type error fails here in milliseconds, with the compiler's message,
//! before any GPU test runs.

use naga_oil::compose::{ComposableModuleDescriptor, Composer, NagaModuleDescriptor};

/// Libraries in dependency order (a library must be added after those it imports).
const LIBRARIES: &[&str] = &[
    "types",
    "rng",
    "sampling",
    "bsdf",
    "scene_bindings",
    "bvh",
    "surface",
    "lights",
    "environment",
];
const ENTRY_POINTS: &[&str] = &["path_trace", "ray_cast", "resolve"];

fn source(name: &str) -> (String, String) {
    let path = format!("{}/src/shaders/{name}.wgsl", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    (path, text)
}

#[test]
fn every_shader_composes_and_validates() {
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
    for name in ENTRY_POINTS {
        let (path, text) = source(name);
        let module = composer
            .make_naga_module(NagaModuleDescriptor {
                source: &text,
                file_path: &path,
                ..Default::default()
            })
            .unwrap_or_else(|e| panic!("{}", e.emit_to_string(&composer)));
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::default(),
        )
        .validate(&module)
        .unwrap_or_else(|e| panic!("{name}: {e:?}"));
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
