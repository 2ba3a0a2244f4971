#define_import_path bevy_path_tracer::surface

#import bevy_path_tracer::scene_bindings::{Material, Triangle, Vertex, Instance, triangles, vertices, instances, materials}
#import bevy_path_tracer::bvh::{RayHit, transform_point, transform_normal}

/// Everything shading needs at a hit, in world space. Both normals face the incoming ray.
struct Surface {
    position: vec3<f32>,
    geometric_normal: vec3<f32>,
    shading_normal: vec3<f32>,
    uv: vec2<f32>,
    material: Material,
}

/// Inverse of the octahedral encoding in `scene::mesh::encode_octahedral` (Cigolle et al.,
/// "A Survey of Efficient Representations for Independent Unit Vectors", JCGT 2014).
fn decode_octahedral(packed: u32) -> vec3<f32> {
    let e = unpack2x16snorm(packed);
    var n = vec3(e, 1.0 - abs(e.x) - abs(e.y));
    if n.z < 0.0 {
        let s = select(vec2(-1.0), vec2(1.0), n.xy >= vec2(0.0));
        n = vec3((1.0 - abs(n.yx)) * s, n.z);
    }
    return normalize(n);
}

fn resolve_surface(hit: RayHit, ray_direction: vec3<f32>) -> Surface {
    let inst = instances[hit.instance];
    let tri = triangles[inst.triangle_offset + hit.triangle];
    let w = vec3(1.0 - hit.barycentrics.x - hit.barycentrics.y, hit.barycentrics);
    let p = w.x * tri.a + w.y * tri.b + w.z * tri.c;

    var s: Surface;
    s.position = transform_point(inst.world_from_object, p);
    var ng = normalize(transform_normal(inst.object_from_world, cross(tri.b - tri.a, tri.c - tri.a)));
    if dot(ng, ray_direction) > 0.0 {
        ng = -ng;
    }
    s.geometric_normal = ng;

    let va = vertices[inst.vertex_offset + tri.index_a];
    let vb = vertices[inst.vertex_offset + tri.index_b];
    let vc = vertices[inst.vertex_offset + tri.index_c];
    let n_obj = w.x * decode_octahedral(va.normal) + w.y * decode_octahedral(vb.normal) + w.z * decode_octahedral(vc.normal);
    var ns = transform_normal(inst.object_from_world, n_obj);
    let len2 = dot(ns, ns);
    // Vertex normals can cancel (a seam, a bad mesh); the geometric normal is always valid.
    ns = select(ng, ns * inverseSqrt(len2), len2 > 1e-12);
    // Keep the shading normal on the side the ray arrives from, as the geometric one.
    if dot(ns, ng) < 0.0 {
        ns = -ns;
    }
    s.shading_normal = ns;
    s.uv = w.x * va.uv + w.y * vb.uv + w.z * vc.uv;
    s.material = materials[inst.material];
    return s;
}

/// Wächter & Binder, "A Fast and Robust Method for Avoiding Self-Intersection", Ray Tracing Gems
/// ch. 6: move the origin off the surface by a few ulps of the position along the geometric
/// normal, so that the offset scales with the magnitude of the coordinates.
fn offset_ray_origin(p: vec3<f32>, n: vec3<f32>) -> vec3<f32> {
    let origin = 1.0 / 32.0;
    let float_scale = 1.0 / 65536.0;
    let int_scale = 256.0;
    let of_i = vec3<i32>(int_scale * n);
    let p_i = bitcast<vec3<f32>>(bitcast<vec3<i32>>(p) + select(of_i, -of_i, p < vec3(0.0)));
    return select(p_i, p + float_scale * n, abs(p) < vec3(origin));
}
