//! Rust and WGSL agree on every shared struct's size and on the traversal's mirrored constants.

use bevy_path_tracer::diagnostics::gpu_types::DIAGNOSTIC_LAYOUTS;
use bevy_path_tracer::testing::{CWBVH_PAD, SLAB_EXIT_SCALE};
use bevy_path_tracer::testing::{DENOISE_LAYOUTS, DENOISE_TILE_SIZE, SHARED_LAYOUTS};

/// The files as one naga module: the imports between them name what is all in it.
fn parse(files: &[&str]) -> naga::Module {
    let source = files
        .join("\n")
        .lines()
        .filter(|l| !l.starts_with("#define_import_path") && !l.starts_with("#import"))
        .collect::<Vec<_>>()
        .join("\n");
    naga::front::wgsl::parse_str(&source).expect("the WGSL parses")
}

/// Every struct in `layouts` has its Rust size in `module`, and every other struct of the
/// module is named in `gpu_only` (structs the GPU alone uses).
fn assert_layouts(module: &naga::Module, layouts: &[(&str, usize)], gpu_only: &[&str]) {
    let mut layouter = naga::proc::Layouter::default();
    layouter.update(module.to_ctx()).unwrap();
    for &(name, rust_size) in layouts {
        let (handle, _) = module
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("struct {name} missing from the WGSL"));
        assert_eq!(layouter[handle].size as usize, rust_size, "size of {name}");
    }
    for (_, t) in module.types.iter() {
        if let (naga::TypeInner::Struct { .. }, Some(name)) = (&t.inner, t.name.as_deref()) {
            assert!(
                layouts.iter().any(|(n, _)| *n == name) || gpu_only.contains(&name),
                "struct {name} has no Rust twin"
            );
        }
    }
}

#[test]
fn wgsl_struct_sizes_match_rust() {
    let module = parse(&[
        include_str!("../src/shaders/types.wgsl"),
        include_str!("../src/shaders/scene_bindings.wgsl"),
        include_str!("../src/diagnostics/shaders/types.wgsl"),
    ]);
    let layouts: Vec<(&str, usize)> = SHARED_LAYOUTS
        .iter()
        .chain(DIAGNOSTIC_LAYOUTS)
        .copied()
        .collect();
    assert_layouts(&module, &layouts, &[]);
}

/// The denoiser's constants and per-instance motion, and its tile size, which the Rust side
/// sizes the tile texture by.
#[test]
fn denoiser_structs_and_tile_size_match_rust() {
    let module = parse(&[
        include_str!("../src/denoise/shaders/denoise.wgsl"),
        include_str!("../src/shaders/maths.wgsl"),
        include_str!("../src/shaders/camera.wgsl"),
    ]);
    assert_layouts(&module, DENOISE_LAYOUTS, &["Guide"]);
    let (_, tile) = module
        .constants
        .iter()
        .find(|(_, c)| c.name.as_deref() == Some("TILE_SIZE"))
        .expect("TILE_SIZE in denoise.wgsl");
    let naga::Expression::Literal(naga::Literal::U32(wgsl)) = module.global_expressions[tile.init]
    else {
        panic!("TILE_SIZE is not a u32 literal");
    };
    assert_eq!(wgsl, DENOISE_TILE_SIZE);
}

/// The node test's margin and exit scale exist twice: in `bvh.wgsl`, and in Rust, whose CPU mirror
/// of the node test checks the built trees against brute force. Each WGSL declaration is parsed
/// on its own, so that naga evaluates its initialiser.
#[test]
fn wgsl_node_test_constants_match_rust() {
    let source = include_str!("../src/shaders/bvh.wgsl");
    for (name, rust) in [
        ("CWBVH_PAD", CWBVH_PAD),
        ("SLAB_EXIT_SCALE", SLAB_EXIT_SCALE),
    ] {
        let prefix = format!("const {name}: f32 = ");
        let line = source
            .lines()
            .find(|l| l.starts_with(&prefix))
            .unwrap_or_else(|| panic!("{name} missing from bvh.wgsl"));
        let module = naga::front::wgsl::parse_str(line).expect("the declaration parses");
        let (_, constant) = module
            .constants
            .iter()
            .find(|(_, c)| c.name.as_deref() == Some(name))
            .unwrap();
        let naga::Expression::Literal(naga::Literal::F32(wgsl)) =
            module.global_expressions[constant.init]
        else {
            panic!("{name} did not evaluate to an f32 literal");
        };
        assert_eq!(wgsl, rust, "{name}: WGSL {wgsl}, Rust {rust}");
    }
}
