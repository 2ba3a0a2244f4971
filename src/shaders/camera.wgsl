#define_import_path bevy_path_tracer::camera

/// The camera ray through point `pixel` (in pixels from the view's top-left corner) of a view of
/// `size` pixels whose inverse projection and view is `world_from_clip`: its origin on the near
/// plane and its unit direction. Two points on the ray are taken from the inverse projection, so
/// any projection Bevy rasterises (perspective, orthographic, custom) is traced the same way.
fn clip_ray(world_from_clip: mat4x4<f32>, size: vec2<u32>, pixel: vec2<f32>) -> array<vec3<f32>, 2> {
    let ndc = vec2(
        pixel.x / f32(size.x) * 2.0 - 1.0,
        1.0 - pixel.y / f32(size.y) * 2.0,
    );
    // Bevy uses reverse z: clip z = 1 is the near plane. z = 0.5 is finite for every projection.
    let near = world_from_clip * vec4(ndc, 1.0, 1.0);
    let mid = world_from_clip * vec4(ndc, 0.5, 1.0);
    let o = near.xyz / near.w;
    let d = normalize(mid.xyz / mid.w - o);
    return array(o, d);
}
