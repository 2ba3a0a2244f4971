//! Rust and WGSL agree on every shared struct's size.

use bevy_path_tracer::gpu_types::SHARED_LAYOUTS;

#[test]
fn wgsl_struct_sizes_match_rust() {
    let source = [
        include_str!("../src/shaders/types.wgsl"),
        include_str!("../src/shaders/scene_bindings.wgsl"),
    ]
    .join("\n");
    let source = source
        .lines()
        .filter(|l| !l.starts_with("#define_import_path"))
        .collect::<Vec<_>>()
        .join("\n");
    let module = naga::front::wgsl::parse_str(&source).expect("the shared WGSL parses");
    let mut layouter = naga::proc::Layouter::default();
    layouter.update(module.to_ctx()).unwrap();
    for &(name, rust_size) in SHARED_LAYOUTS {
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
    assert_eq!(structs, SHARED_LAYOUTS.len());
}
