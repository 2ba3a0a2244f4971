#define_import_path bevy_path_tracer::surface

#import bevy_path_tracer::scene_bindings::{INSTANCE_MATERIAL_MASK, Material, Triangle, Vertex, Instance, load_triangle, vertices, instances, materials, TEXTURE_PRESENT, TEXTURE_TWO_CHANNEL, MATERIAL_FLIP_NORMAL_Y}
#import bevy_path_tracer::bvh::{RayHit, transform_point, transform_vector, transform_normal}
#import bevy_render::maths::{PI_2, orthonormalize}
#import bevy_path_tracer::maths::decode_octahedral
#import bevy_path_tracer::textures::{sample_texture, material_uv}
#import bevy_path_tracer::types::ShadingMaterial

/// Everything shading needs at a hit, in world space. Both normals face the incoming ray.
struct Surface {
    position: vec3<f32>,
    geometric_normal: vec3<f32>,
    shading_normal: vec3<f32>,
    uv: vec2<f32>,
    /// The ray arrived on the side the triangle's winding calls front (outside, for a solid).
    front_face: bool,
    /// The material with its textures applied.
    material: ShadingMaterial,
    /// Emitted radiance: the emissive factor times its texture.
    emission: vec3<f32>,
    /// The emissive factor alone, which the light table's probabilities were built from.
    emissive_factor: vec3<f32>,
    /// `MATERIAL_*` flags.
    flags: u32,
    /// Beer–Lambert coefficient per metre inside the solid this surface bounds.
    absorption: vec3<f32>,
}

/// Bit 16 of `Vertex::tangent`: the vertex has a tangent.
const TANGENT_PRESENT: u32 = 0x10000u;
const TANGENT_NEGATIVE_BITANGENT: u32 = 0x8000u;

/// Inverse of `maths::encode_tangent`: the tangent as an angle about the decoded normal.
fn decode_tangent(packed: u32, n: vec3<f32>) -> vec3<f32> {
    let angle = f32(packed & 0x7fffu) * (PI_2 / 32768.0);
    let basis = orthonormalize(n);
    return cos(angle) * basis[0] + sin(angle) * basis[1];
}

fn resolve_surface(hit: RayHit, ray_direction: vec3<f32>) -> Surface {
    let inst = instances[hit.instance];
    let tri = load_triangle(inst.triangle_offset + hit.triangle);
    let w = vec3(1.0 - hit.barycentrics.x - hit.barycentrics.y, hit.barycentrics);
    let p = w.x * tri.a + w.y * tri.b + w.z * tri.c;

    var s: Surface;
    s.position = transform_point(inst.world_from_object, p);
    let ng_front = normalize(transform_normal(inst.object_from_world, cross(tri.b - tri.a, tri.c - tri.a)));
    s.front_face = dot(ng_front, ray_direction) < 0.0;
    let ng = select(-ng_front, ng_front, s.front_face);
    s.geometric_normal = ng;

    let va = vertices[inst.vertex_offset + tri.index_a];
    let vb = vertices[inst.vertex_offset + tri.index_b];
    let vc = vertices[inst.vertex_offset + tri.index_c];
    let na = decode_octahedral(va.normal);
    let nb = decode_octahedral(vb.normal);
    let nc = decode_octahedral(vc.normal);
    var ns = transform_normal(inst.object_from_world, w.x * na + w.y * nb + w.z * nc);
    let len2 = dot(ns, ns);
    // Vertex normals can cancel (a seam, a bad mesh); the geometric normal is always valid.
    ns = select(ng_front, ns * inverseSqrt(len2), len2 > 1e-12);
    // Vertex normals that disagree with the winding (a mirrored mesh) follow the winding.
    ns = select(ns, -ns, dot(ns, ng_front) < 0.0);
    s.uv = w.x * va.uv + w.y * vb.uv + w.z * vc.uv;

    let m = materials[inst.material & INSTANCE_MATERIAL_MASK];
    let uv = material_uv(m, s.uv);
    s.flags = m.flags;

#ifdef NORMAL_MAPS
    let has_tangents = (va.tangent & vb.tangent & vc.tangent & TANGENT_PRESENT) != 0u;
    if (m.normal_map_texture.flags & TEXTURE_PRESENT) != 0u && has_tangents {
        let t_obj = w.x * decode_tangent(va.tangent, na) + w.y * decode_tangent(vb.tangent, nb) + w.z * decode_tangent(vc.tangent, nc);
        var t = transform_vector(inst.world_from_object, t_obj);
        // Gram–Schmidt against the interpolated normal; B = sign · N × T, as Bevy builds it.
        t = t - ns * dot(ns, t);
        let t_len2 = dot(t, t);
        if t_len2 > 1e-12 {
            t *= inverseSqrt(t_len2);
            let sign = select(1.0, -1.0, (va.tangent & TANGENT_NEGATIVE_BITANGENT) != 0u);
            let b = sign * cross(ns, t);
            let texel = sample_texture(m.normal_map_texture, uv);
            var nt = texel.rgb * 2.0 - 1.0;
            if (m.normal_map_texture.flags & TEXTURE_TWO_CHANNEL) != 0u {
                nt.z = sqrt(max(1.0 - nt.x * nt.x - nt.y * nt.y, 0.0));
            }
            if (m.flags & MATERIAL_FLIP_NORMAL_Y) != 0u {
                nt.y = -nt.y;
            }
            let mapped = nt.x * t + nt.y * b + nt.z * ns;
            let mapped_len2 = dot(mapped, mapped);
            ns = select(ns, mapped * inverseSqrt(mapped_len2), mapped_len2 > 1e-12);
        }
    }
#endif
    ns = select(-ns, ns, s.front_face);
    // A shading normal may never face away from the geometry or the viewer: a normal map that
    // points into the surface, or a view grazing a smoothed silhouette, shades with the
    // geometric normal instead, which neither leaks light nor creates it.
    if dot(ns, ng) <= 0.0 || dot(ns, -ray_direction) <= 1e-4 {
        ns = ng;
    }
    s.shading_normal = ns;

    let base = m.base_color * sample_texture(m.base_color_texture, uv);
    let mr = sample_texture(m.metallic_roughness_texture, uv);
    // glTF's metallic-roughness texture: roughness in G, metallic in B.
    let roughness = saturate(m.perceptual_roughness * mr.g);
    let metallic = saturate(m.metallic * mr.b);
    s.emissive_factor = m.emissive;
    s.emission = m.emissive * sample_texture(m.emissive_texture, uv).rgb;
    s.absorption = m.absorption;

    let st = m.specular_transmission;
    let diffuse_base = base.rgb * (1.0 - metallic) * (1.0 - st);
    var sm: ShadingMaterial;
    sm.base_color = base.rgb;
    sm.perceptual_roughness = roughness;
    sm.alpha = roughness * roughness;
    sm.diffuse = diffuse_base * (1.0 - m.diffuse_transmission);
    sm.diffuse_transmission = diffuse_base * m.diffuse_transmission;
    sm.normal_reflectance = mix(m.f0_dielectric, base.rgb, metallic);
    sm.transmission = st * (1.0 - metallic);
    sm.thin = select(0u, 1u, m.thickness <= 0.0);
    sm.eta = select(select(1.0 / m.ior, m.ior, s.front_face), m.ior, sm.thin != 0u);
    s.material = sm;
    return s;
}

/// Wächter & Binder, "A Fast and Robust Method for Avoiding Self-Intersection", Ray Tracing Gems
/// ch. 6: move the origin off the surface by a few ulps of the position along the geometric
/// normal, so that the offset scales with the magnitude of the coordinates.
///
/// Their fixed offset for components near zero (2⁻¹⁶) assumes a scene of unit scale: a hit
/// point rebuilt from vertices at ±500 (a scene in millimetres) carries an error of several
/// ulps of 500 in every component, so a floor at y = 0 shadowed itself. Here the small
/// components move by as many ulps of the point's largest component as the others move of
/// their own (256), and by at least 2⁻¹⁶.
fn offset_ray_origin(p: vec3<f32>, n: vec3<f32>) -> vec3<f32> {
    let origin = 1.0 / 32.0;
    let int_scale = 256.0;
    let largest = max(max(abs(p.x), abs(p.y)), abs(p.z));
    let float_scale = max(1.0 / 65536.0, largest * (int_scale / 8388608.0));
    let of_i = vec3<i32>(int_scale * n);
    let p_i = bitcast<vec3<f32>>(bitcast<vec3<i32>>(p) + select(of_i, -of_i, p < vec3(0.0)));
    return select(p_i, p + float_scale * n, abs(p) < vec3(origin));
}
