//! Rust and WGSL agree on every shared struct's size and on the traversal's mirrored constants.

use bevy_path_tracer::diagnostics::gpu_types::DIAGNOSTIC_LAYOUTS;
use bevy_path_tracer::testing::SHARED_LAYOUTS;
use bevy_path_tracer::testing::{CWBVH_PAD, SLAB_EXIT_SCALE};

#[test]
fn wgsl_struct_sizes_match_rust() {
    let source = [
        include_str!("../src/shaders/types.wgsl"),
        include_str!("../src/shaders/scene_bindings.wgsl"),
        include_str!("../src/diagnostics/shaders/types.wgsl"),
    ]
    .join("\n");
    // One module: the imports between these files name structs that are all in it.
    let source = source
        .lines()
        .filter(|l| !l.starts_with("#define_import_path") && !l.starts_with("#import"))
        .collect::<Vec<_>>()
        .join("\n");
    let module = naga::front::wgsl::parse_str(&source).expect("the shared WGSL parses");
    let mut layouter = naga::proc::Layouter::default();
    layouter.update(module.to_ctx()).unwrap();
    let layouts: Vec<(&str, usize)> = SHARED_LAYOUTS
        .iter()
        .chain(DIAGNOSTIC_LAYOUTS)
        .copied()
        .collect();
    for &(name, rust_size) in &layouts {
        let (handle, _) = module
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("struct {name} missing from the WGSL"));
        assert_eq!(layouter[handle].size as usize, rust_size, "size of {name}");
    }
    // And nothing in the WGSL lacks a Rust twin.
    let structs = module
        .types
        .iter()
        .filter(|(_, t)| matches!(t.inner, naga::TypeInner::Struct { .. }))
        .count();
    assert_eq!(structs, layouts.len());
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
