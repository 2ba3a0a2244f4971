#define_import_path bevy_path_tracer::bvh

#import bevy_path_tracer::types::NO_HIT
#import bevy_path_tracer::scene_bindings::{BvhNode, CwbvhNode, Triangle, Instance, Material, INSTANCE_MATERIAL_MASK, INSTANCE_ALPHA, INSTANCE_CULL, INSTANCE_MIRRORED, INSTANCE_MERGED, tlas_nodes, blas_nodes, load_triangle, instances, scene_info, vertices, materials, MATERIAL_ALPHA_MASK, MATERIAL_ALPHA_BLEND, MATERIAL_CULL_BACK, MATERIAL_CULL_FRONT}
#import bevy_path_tracer::textures::{sample_texture, material_uv}
#import bevy_path_tracer::rng::pcg_hash

/// Rays end here at the latest. Empty BVH children are parked beyond it (see `scene::bvh`).
const RAY_T_FAR: f32 = 1e30;
const INF: f32 = 3.402823466e38;
// Ordered traversal pushes at most one node per level, so a stack as deep as the scene's deepest
// tree never overflows. The sizes come from the scene (`SceneFeatures::with_stacks`), rounded to
// a few buckets: WGSL zero-initialises these arrays on every call, and sizing them for the
// deepest tree any scene might have cost the Cornell box half its ray rate.
const BLAS_STACK_SIZE: u32 = #{BLAS_STACK_SIZE}u;
const TLAS_STACK_SIZE: u32 = #{TLAS_STACK_SIZE}u;

/// Stop at the first accepted hit (shadow rays).
const RAY_ANY_HIT: u32 = 1u;
/// Honour the materials' `cull_mode` (camera rays only, as raster culls what the camera sees;
/// secondary rays see both faces, so that light leaves solids and glass the physical way).
const RAY_CULL: u32 = 2u;

struct RayHit {
    t: f32,
    instance: u32,
    /// Leaf-order triangle index within the instance's mesh.
    triangle: u32,
    /// Barycentric weights of vertices b and c.
    barycentrics: vec2<f32>,
}

/// 1/d with zero components replaced by a tiny value, so slab tests never compute 0 · ∞.
fn safe_inverse(d: vec3<f32>) -> vec3<f32> {
    let tiny = vec3(1e-30);
    return 1.0 / select(d, tiny, abs(d) < tiny);
}

/// Rounding in the slab test can make a ray that grazes a box's face, edge or corner (a vertex
/// of the mesh, since boxes are tight) miss it. Scaling the exit distance by 1 + 2γ(3) keeps
/// the test conservative (Ize, "Robust BVH Ray Traversal", JCGT 2013).
const SLAB_EXIT_SCALE: f32 = 1.0000004;

/// Entry distance of the ray into the box, or INF when it misses within [0, t_max].
fn intersect_aabb(o: vec3<f32>, inv_d: vec3<f32>, t_max: f32, bmin: vec3<f32>, bmax: vec3<f32>) -> f32 {
    let t0 = (bmin - o) * inv_d;
    let t1 = (bmax - o) * inv_d;
    let near = min(t0, t1);
    let far = max(t0, t1);
    let t_enter = max(max(near.x, near.y), max(near.z, 0.0));
    let t_exit = min(min(far.x, far.y), far.z) * SLAB_EXIT_SCALE;
    if t_enter > t_max {
        return INF;
    }
    return select(INF, t_enter, t_enter <= t_exit);
}

// A ray prepared for the watertight test of Woop, Benthin & Wald, "Watertight Ray/Triangle
// Intersection", JCGT 2013: the axis of largest |d| becomes z and a shear maps d onto +z, so that
// neighbouring triangles evaluate their shared edge with the same arithmetic and no ray slips
// between them. Two forms: with the vertices stored in every axis order, or permuted per test.
#ifdef AXIS_ORDER_COPIES
/// With `AXIS_ORDER_COPIES` the triangle buffer holds every triangle three times, in the three
/// cyclic axis orders (`scene::geometry::append_axis_order_copies`), and a ray reads the copy whose
/// third coordinate is its axis of largest |d|. The permutation then costs an address per ray
/// rather than arithmetic per test, and a sheared coordinate is one fused multiply-add, a[kx] −
/// Sx·a[kz], as in Woop et al.; with the order chosen per test instead, the path tracer took
/// 2.7 % longer per sample on the Cornell box on an H100, and tray_racing's Cornell-box rays 3 %
/// longer on an H200 (docs/notes/optimisation.md). kx and ky are not swapped
/// for d[kz] < 0: that only negates all three edge functions, and both windings count as hits.
struct WatertightRay {
    /// The origin in the copy's axis order.
    origin: vec3<f32>,
    /// Sx, Sy and Sz: d[kx]/d[kz], d[ky]/d[kz] and 1/d[kz].
    shear: vec3<f32>,
    /// The first triangle of the ray's copy.
    copy_base: u32,
}

fn watertight_ray(o: vec3<f32>, d: vec3<f32>) -> WatertightRay {
    let a = abs(d);
    let z_is_x = a.x > a.y && a.x > a.z;
    let z_is_y = !z_is_x && a.y > a.z;
    // Copy 1 holds (y, z, x), copy 2 (z, x, y), copy 0 the triangles as they are.
    let rd = select(select(d, d.zxy, z_is_y), d.yzx, z_is_x);
    var r: WatertightRay;
    r.origin = select(select(o, o.zxy, z_is_y), o.yzx, z_is_x);
    r.shear = vec3(rd.x / rd.z, rd.y / rd.z, 1.0 / rd.z);
    r.copy_base = select(select(0u, 2u, z_is_y), 1u, z_is_x) * scene_info.axis_copy_stride;
    return r;
}

/// Triangle `index` of the buffer as the triangle test of ray `r` reads it.
fn test_triangle(r: WatertightRay, index: u32) -> Triangle {
    return load_triangle(r.copy_base + index);
}

/// Triangle `index` as it is, for the hit filters, which decide facing in the mesh's own axes:
/// `tested` is in the ray's axis order, so the first copy is read.
fn own_triangle(tested: Triangle, index: u32) -> Triangle {
    return load_triangle(index);
}

/// Returns (t, barycentric b, barycentric c) of a hit closer than `t_max`, or t = INF. Both
/// windings count as hits. The vertices are in `r`'s axis order (`test_triangle`).
fn intersect_triangle(r: WatertightRay, t_max: f32, pa: vec3<f32>, pb: vec3<f32>, pc: vec3<f32>) -> vec3<f32> {
    let a = pa - r.origin;
    let b = pb - r.origin;
    let c = pc - r.origin;
    let ax = a.x - r.shear.x * a.z;
    let ay = a.y - r.shear.y * a.z;
    let bx = b.x - r.shear.x * b.z;
    let by = b.y - r.shear.y * b.z;
    let cx = c.x - r.shear.x * c.z;
    let cy = c.y - r.shear.y * c.z;
    let e = edge_functions(ax, ay, bx, by, cx, cy);
    if edges_miss(e) {
        return vec3(INF, 0.0, 0.0);
    }
    return hit_from_edges(t_max, e, (e.x * a.z + e.y * b.z + e.z * c.z) * r.shear.z);
}
#else
/// The permutation and shear are folded into three row vectors, so that a vertex's sheared
/// coordinates are dot products: `row_x` is 1 at kx and −d[kx]/d[kz] at kz, `row_y` likewise,
/// `row_z` is 1/d[kz] at kz. The other entries are exact zeros, so each dot product evaluates
/// the same terms as Woop et al.'s a[kx] − Sx·a[kz] and is the same function of the vertex in
/// every triangle, which is what keeps shared edges watertight. Indexing the vertices by a
/// run-time axis instead cost 5–13 % of the ray rate on an H200 (docs/notes/optimisation.md); a
/// Möller–Trumbore test would gain a little more but leaks through shared edges
/// (`tests/traversal.rs` catches it).
struct WatertightRay {
    origin: vec3<f32>,
    row_x: vec3<f32>,
    row_y: vec3<f32>,
    row_z: vec3<f32>,
}

fn watertight_ray(o: vec3<f32>, d: vec3<f32>) -> WatertightRay {
    // The axes as one-hot masks rather than run-time indices, so that no vector is indexed
    // dynamically. kz is the axis of largest |d|; kx and ky follow it cyclically, swapped when
    // d[kz] < 0 to keep the sheared triangle's winding.
    let a = abs(d);
    let z_is_x = a.x > a.y && a.x > a.z;
    let z_is_y = !z_is_x && a.y > a.z;
    let ez = select(select(vec3(0.0, 0.0, 1.0), vec3(0.0, 1.0, 0.0), z_is_y), vec3(1.0, 0.0, 0.0), z_is_x);
    let next = ez.zxy;
    let after = next.zxy;
    // With one-hot masks these dot products are exact: one component, the others times zero.
    let dz = dot(d, ez);
    let flip = dz < 0.0;
    let ex = select(next, after, flip);
    let ey = select(after, next, flip);
    var r: WatertightRay;
    r.origin = o;
    r.row_x = ex - (dot(d, ex) / dz) * ez;
    r.row_y = ey - (dot(d, ey) / dz) * ez;
    r.row_z = (1.0 / dz) * ez;
    return r;
}

/// Triangle `index` of the buffer as the triangle test reads it: as it is, without copies.
fn test_triangle(r: WatertightRay, index: u32) -> Triangle {
    return load_triangle(index);
}

/// Triangle `index` as it is, for the hit filters: the one tested, without copies.
fn own_triangle(tested: Triangle, index: u32) -> Triangle {
    return tested;
}

/// Returns (t, barycentric b, barycentric c) of a hit closer than `t_max`, or t = INF. Both windings count as hits.
fn intersect_triangle(r: WatertightRay, t_max: f32, pa: vec3<f32>, pb: vec3<f32>, pc: vec3<f32>) -> vec3<f32> {
    let a = pa - r.origin;
    let b = pb - r.origin;
    let c = pc - r.origin;
    let ax = dot(a, r.row_x);
    let ay = dot(a, r.row_y);
    let bx = dot(b, r.row_x);
    let by = dot(b, r.row_y);
    let cx = dot(c, r.row_x);
    let cy = dot(c, r.row_y);
    let e = edge_functions(ax, ay, bx, by, cx, cy);
    if edges_miss(e) {
        return vec3(INF, 0.0, 0.0);
    }
    // The z rows only after the edge test, which most triangles fail: computed before it, this
    // form ran 1.8 % slower on an H200 (docs/notes/optimisation.md).
    return hit_from_edges(t_max, e, e.x * dot(a, r.row_z) + e.y * dot(b, r.row_z) + e.z * dot(c, r.row_z));
}
#endif

/// The watertight test's edge functions (u, v, w) of a triangle whose vertices, translated to
/// the ray's origin and sheared, are (ax, ay), (bx, by), (cx, cy): shared by both forms.
fn edge_functions(ax: f32, ay: f32, bx: f32, by: f32, cx: f32, cy: f32) -> vec3<f32> {
    return vec3(cx * by - cy * bx, ax * cy - ay * cx, bx * ay - by * ax);
}

/// Whether edge functions `e` rule the triangle out: signs that differ (the ray passes
/// outside; both windings count as hits), or all zero (the triangle is edge-on to the ray).
fn edges_miss(e: vec3<f32>) -> bool {
    if (e.x < 0.0 || e.y < 0.0 || e.z < 0.0) && (e.x > 0.0 || e.y > 0.0 || e.z > 0.0) {
        return true;
    }
    return e.x + e.y + e.z == 0.0;
}

/// The test's end for edge functions `e` that passed `edges_miss`, with `t_scaled` the hit's
/// distance times their sum: (t, barycentric b, barycentric c) of a hit closer than `t_max`, or
/// t = INF.
fn hit_from_edges(t_max: f32, e: vec3<f32>, t_scaled: f32) -> vec3<f32> {
    let det = e.x + e.y + e.z;
    // Compare t against (0, t_max) before dividing, with det's sign folded in.
    let s = select(1.0, -1.0, det < 0.0);
    if t_scaled * s <= 0.0 || t_scaled * s >= t_max * abs(det) {
        return vec3(INF, 0.0, 0.0);
    }
    let inv_det = 1.0 / det;
    return vec3(t_scaled * inv_det, e.y * inv_det, e.z * inv_det);
}

fn transform_point(m: array<vec4<f32>, 3>, p: vec3<f32>) -> vec3<f32> {
    let h = vec4(p, 1.0);
    return vec3(dot(m[0], h), dot(m[1], h), dot(m[2], h));
}

fn transform_vector(m: array<vec4<f32>, 3>, v: vec3<f32>) -> vec3<f32> {
    return vec3(dot(m[0].xyz, v), dot(m[1].xyz, v), dot(m[2].xyz, v));
}

/// Normals transform by the inverse transpose: with `m` = object_from_world, that is mᵀ.
fn transform_normal(object_from_world: array<vec4<f32>, 3>, n: vec3<f32>) -> vec3<f32> {
    return object_from_world[0].xyz * n.x + object_from_world[1].xyz * n.y + object_from_world[2].xyz * n.z;
}

/// How far each quantised child box is widened, in grid cells (`scene::bvh::nodes::CWBVH_PAD`, which
/// says why).
const CWBVH_PAD: f32 = 1.0 / 1024.0;

/// BLAS node `index` (of the packed buffer), from its five words.
fn load_cwbvh_node(index: u32) -> CwbvhNode {
    let base = 5u * index;
    let w0 = blas_nodes[base];
    let w1 = blas_nodes[base + 1u];
    let w2 = blas_nodes[base + 2u];
    let w3 = blas_nodes[base + 3u];
    let w4 = blas_nodes[base + 4u];
    return CwbvhNode(bitcast<vec3<f32>>(w0.xyz), w0.w, w1.x, w1.y, w1.zw, w2.xy, w2.zw, w3.xy, w3.zw, w4.xy, w4.zw);
}

/// The four bytes of `w` as floats (exact: every byte is an integer below 2²⁴), by plain
/// conversion. NVIDIA's integer-to-float instruction can take one byte of a register as its
/// operand, so the shift, mask and conversion can fold into one instruction a byte. Building the
/// floats by hand instead (each byte ORed into the mantissa of 2²³, then 2²³ subtracted) made
/// the node test 11 % slower on an H100 (docs/notes/optimisation.md, "Kept").
fn byte_values(w: u32) -> vec4<f32> {
    return vec4<f32>((vec4(w) >> vec4(0u, 8u, 16u, 24u)) & vec4(0xffu));
}

/// The children of CWBVH node `n` that the ray enters within [0, t_max], as a hit mask in the
/// layout of Ylitie, Karras and Laine (HPG 2017, section 3.2): bits 24–31 are the inner
/// children, at 24 + (slot ^ octant) so that the highest set bit is the nearest child in the
/// ray's octant (obvhs orders the slots for that); bits 0–23 are the triangles of the leaf
/// children, at their offsets from `n.triangle_base`.
fn intersect_cwbvh_node(n: CwbvhNode, o: vec3<f32>, inv_d: vec3<f32>, oct_inv4: u32, t_max: f32) -> u32 {
    // The ray in the node's grid: t = q · cell/d + (p − o)/d, the padding folded into the
    // offsets of the near and the far planes.
    let cell = bitcast<vec3<f32>>(((vec3(n.e_imask) >> vec3(0u, 8u, 16u)) & vec3(0xffu)) << vec3(23u));
    let scale = cell * inv_d;
    let offset = (n.p - o) * inv_d;
    let pad = CWBVH_PAD * abs(scale);
    let near_offset = offset - pad;
    let far_offset = offset + pad;
    let negative = inv_d < vec3(0.0);
    var hits = 0u;
    for (var half = 0u; half < 2u; half += 1u) {
        let child_meta = n.child_meta[half];
        let near_x = byte_values(select(n.min_x[half], n.max_x[half], negative.x));
        let far_x = byte_values(select(n.max_x[half], n.min_x[half], negative.x));
        let near_y = byte_values(select(n.min_y[half], n.max_y[half], negative.y));
        let far_y = byte_values(select(n.max_y[half], n.min_y[half], negative.y));
        let near_z = byte_values(select(n.min_z[half], n.max_z[half], negative.z));
        let far_z = byte_values(select(n.max_z[half], n.min_z[half], negative.z));
        let t_near = max(
            max(near_x * scale.x + near_offset.x, near_y * scale.y + near_offset.y),
            max(near_z * scale.z + near_offset.z, vec4(0.0)),
        );
        let t_far = min(
            min(min(far_x * scale.x + far_offset.x, far_y * scale.y + far_offset.y), far_z * scale.z + far_offset.z) * SLAB_EXIT_SCALE,
            vec4(t_max),
        );
        let entered = t_near <= t_far;
        // Per slot: how many bits it sets (1 for an inner child, the unary triangle count for a
        // leaf, 0 when empty) and where (see above).
        let inner = ((child_meta & (child_meta << 1u)) & 0x10101010u) >> 4u;
        let bit_index = (child_meta ^ (oct_inv4 & (inner * 0xffu))) & 0x1f1f1f1fu;
        let child_bits = (child_meta >> 5u) & 0x07070707u;
        for (var j = 0u; j < 4u; j += 1u) {
            if entered[j] {
                hits |= ((child_bits >> (8u * j)) & 0xffu) << ((bit_index >> (8u * j)) & 0xffu);
            }
        }
    }
    return hits;
}

/// Closest hit within one instance's BLAS, a CWBVH traversed as in Ylitie, Karras and Laine
/// (HPG 2017, algorithm 1): the stack holds groups of a node's children still to visit (x the
/// first child's index, y the hit mask), so one entry stands for up to seven nodes. The ray is
/// in object space with an unnormalised direction, so t is the same parameter as in world space
/// and `hit.t` carries across instances.
///
/// `stack` belongs to the ray, not to this call, so it is initialised once per ray rather than
/// once per instance the ray visits; each call leaves it empty.
fn traverse_blas(inst: Instance, instance_index: u32, o: vec3<f32>, d: vec3<f32>, flags: u32, seed: u32, hit: ptr<function, RayHit>, stack: ptr<function, array<vec2<u32>, BLAS_STACK_SIZE>>) {
    let any_hit = (flags & RAY_ANY_HIT) != 0u;
    let inv_d = safe_inverse(d);
    let wray = watertight_ray(o, d);
    // 7 − the ray's octant in every byte, with x as bit 2 (obvhs's `ray_get_octant_inv4`).
    let oct_inv4 = select(0x04040404u, 0u, d.x < 0.0) | select(0x02020202u, 0u, d.y < 0.0) | select(0x01010101u, 0u, d.z < 0.0);
    var sp = 0u;
    // The root, as the only child of a virtual parent: bit 31 set, index 0.
    var node_group = vec2(0u, 0x80000000u);
    loop {
        var triangle_group = vec2(0u);
        if (node_group.y & 0xff000000u) != 0u {
            let group = node_group.y;
            let bit = firstLeadingBit(group & 0xff000000u);
            node_group.y = group & ~(1u << bit);
            if (node_group.y & 0xff000000u) != 0u {
                (*stack)[sp] = node_group;
                sp = min(sp + 1u, BLAS_STACK_SIZE - 1u);
            }
            // Inner children are stored in slot order: count the inner slots below this one
            // (the group's low byte is the parent's inner mask).
            let slot = (bit - 24u) ^ (oct_inv4 & 0xffu);
            let index = node_group.x + countOneBits(group & ~(0xffffffffu << slot));
            let n = load_cwbvh_node(inst.node_offset + index);
            let hits = intersect_cwbvh_node(n, o, inv_d, oct_inv4, (*hit).t);
            node_group = vec2(n.child_base, (hits & 0xff000000u) | (n.e_imask >> 24u));
            triangle_group = vec2(n.triangle_base, hits & 0x00ffffffu);
        }
        while triangle_group.y != 0u {
            let bit = firstLeadingBit(triangle_group.y);
            triangle_group.y &= ~(1u << bit);
            if intersect_triangle_at(inst, instance_index, wray, d, triangle_group.x + bit, flags, seed, hit) && any_hit {
                return;
            }
        }
        if (node_group.y & 0xff000000u) == 0u {
            if sp == 0u {
                break;
            }
            sp -= 1u;
            node_group = (*stack)[sp];
        }
    }
}

/// Whether a hit the triangle test found counts: alpha-masked, alpha-blended (stochastically,
/// with probability α) and culled faces let the ray pass. Only compiled for scenes that have
/// such materials.
fn accept_hit(inst: Instance, tri: Triangle, local: u32, barycentrics: vec2<f32>, d: vec3<f32>, flags: u32, seed: u32) -> bool {
    let cull = (flags & RAY_CULL) != 0u && (inst.material & INSTANCE_CULL) != 0u;
    if !cull && (inst.material & INSTANCE_ALPHA) == 0u {
        return true;
    }
    // A merged instance holds only opaque sources (no alpha), so what it may cull is its source's
    // material. Its triangles are in world space, where a mirroring source's winding is already
    // flipped, and it never has the mirrored flag itself.
    var source = inst;
    if (inst.material & INSTANCE_MERGED) != 0u {
        source = instances[inst.vertex_offset + tri.index_a];
    }
    let m = materials[source.material & INSTANCE_MATERIAL_MASK];
#ifdef CULLING
    if cull {
        // Raster decides facing by screen-space winding, which a mirroring transform flips.
        let front = (dot(d, cross(tri.b - tri.a, tri.c - tri.a)) < 0.0) != ((inst.material & INSTANCE_MIRRORED) != 0u);
        if (front && (m.flags & MATERIAL_CULL_FRONT) != 0u) || (!front && (m.flags & MATERIAL_CULL_BACK) != 0u) {
            return false;
        }
    }
#endif
#ifdef ALPHA
    if (m.flags & (MATERIAL_ALPHA_MASK | MATERIAL_ALPHA_BLEND)) != 0u {
        let w = vec3(1.0 - barycentrics.x - barycentrics.y, barycentrics);
        let uv = w.x * vertices[inst.vertex_offset + tri.index_a].uv
            + w.y * vertices[inst.vertex_offset + tri.index_b].uv
            + w.z * vertices[inst.vertex_offset + tri.index_c].uv;
        let alpha = m.base_color.a * sample_texture(m.base_color_texture, material_uv(m, uv)).a;
        if (m.flags & MATERIAL_ALPHA_MASK) != 0u {
            return alpha >= m.alpha_cutoff;
        }
        // Stochastic opacity: one hash per ray and triangle, so a ray decides once per surface.
        let u = f32(pcg_hash(seed ^ pcg_hash(local ^ (inst.triangle_offset * 31u))) >> 8u) * (1.0 / 16777216.0);
        return u < alpha;
    }
#endif
    return true;
}

/// Tests leaf-order triangle `local` of the instance and records an accepted hit closer than
/// `hit.t`; returns whether it did.
fn intersect_triangle_at(inst: Instance, instance_index: u32, wray: WatertightRay, d: vec3<f32>, local: u32, flags: u32, seed: u32, hit: ptr<function, RayHit>) -> bool {
    let tri = test_triangle(wray, inst.triangle_offset + local);
    let h = intersect_triangle(wray, (*hit).t, tri.a, tri.b, tri.c);
    var accepted = h.x < (*hit).t;
#ifdef HIT_FILTER
    accepted = accepted && accept_hit(inst, own_triangle(tri, inst.triangle_offset + local), local, h.yz, d, flags, seed);
#endif
    if accepted {
        // A merged instance's hit is its source's, which is what shading reads.
        let merged = (inst.material & INSTANCE_MERGED) != 0u;
        (*hit).t = h.x;
        (*hit).instance = select(instance_index, inst.vertex_offset + tri.index_a, merged);
        (*hit).triangle = select(local, tri.index_b, merged);
        (*hit).barycentrics = h.yz;
    }
    return accepted;
}

fn intersect_instances(o: vec3<f32>, d: vec3<f32>, first: u32, count: u32, flags: u32, seed: u32, hit: ptr<function, RayHit>, stack: ptr<function, array<vec2<u32>, BLAS_STACK_SIZE>>) {
    let any_hit = (flags & RAY_ANY_HIT) != 0u;
    for (var i = 0u; i < count; i += 1u) {
        let index = first + i;
        let inst = instances[index];
        let lo = transform_point(inst.object_from_world, o);
        let ld = transform_vector(inst.object_from_world, d);
        traverse_blas(inst, index, lo, ld, flags, seed, hit, stack);
        if any_hit && (*hit).instance != NO_HIT {
            return;
        }
    }
}

/// The closest hit along o + t·d for t in (0, t_max), over the two-level BVH.
fn trace_closest(o: vec3<f32>, d: vec3<f32>, t_max: f32) -> RayHit {
    return trace_ray(o, d, t_max, 0u);
}

/// Whether anything lies along o + t·d for t in (0, t_max): stops at the first hit found.
fn trace_occluded(o: vec3<f32>, d: vec3<f32>, t_max: f32) -> bool {
    return trace_ray(o, d, t_max, RAY_ANY_HIT).instance != NO_HIT;
}

/// The closest (or, with `RAY_ANY_HIT`, the first) hit along o + t·d within (0, t_max); `flags`
/// holds `RAY_*` bits.
fn trace_ray(o: vec3<f32>, d: vec3<f32>, t_max: f32, flags: u32) -> RayHit {
    let any_hit = (flags & RAY_ANY_HIT) != 0u;
    var seed = 0u;
#ifdef ALPHA
    let ob = bitcast<vec3<u32>>(o);
    let db = bitcast<vec3<u32>>(d);
    seed = pcg_hash(ob.x ^ pcg_hash(ob.y ^ pcg_hash(ob.z ^ pcg_hash(db.x ^ pcg_hash(db.y ^ pcg_hash(db.z))))));
#endif
    var hit: RayHit;
    hit.t = t_max;
    hit.instance = NO_HIT;
    var blas_stack: array<vec2<u32>, BLAS_STACK_SIZE>;
#ifdef SINGLE_INSTANCE
    // The instance tree has one leaf, so there is nothing to choose: walk its BLAS directly.
    // Nothing of the tree (its stack, the far child, the world-space ray) then stays live while
    // the BLAS is walked, which is most of a ray's time (docs/notes/optimisation.md, "Kept").
    // The leaf is read from the uniform copy rather than `instances`, so its fields are
    // constants the walk never holds in registers.
    let inst = scene_info.single_instance;
#ifdef WORLD_SPACE_INSTANCE
    // Its transform is the identity, so the ray goes in as it is.
    traverse_blas(inst, 0u, o, d, flags, seed, &hit, &blas_stack);
#else
    traverse_blas(inst, 0u, transform_point(inst.object_from_world, o), transform_vector(inst.object_from_world, d), flags, seed, &hit, &blas_stack);
#endif
#else
    let inv_d = safe_inverse(d);
    var stack: array<u32, TLAS_STACK_SIZE>;
    var sp = 0u;
    var node = 0u;
    loop {
        let n = tlas_nodes[node];
        let tl = intersect_aabb(o, inv_d, hit.t, n.left_min, n.left_max);
        let tr = intersect_aabb(o, inv_d, hit.t, n.right_min, n.right_max);
        var enter_left = tl < INF;
        var enter_right = tr < INF;
        if enter_left && n.left_count > 0u {
            intersect_instances(o, d, n.left_index, n.left_count, flags, seed, &hit, &blas_stack);
            enter_left = false;
        }
        if enter_right && n.right_count > 0u {
            intersect_instances(o, d, n.right_index, n.right_count, flags, seed, &hit, &blas_stack);
            enter_right = false;
        }
        if any_hit && hit.instance != NO_HIT {
            break;
        }
        if enter_left && enter_right {
            let left_first = tl <= tr;
            stack[sp] = select(n.left_index, n.right_index, left_first);
            sp = min(sp + 1u, TLAS_STACK_SIZE - 1u);
            node = select(n.right_index, n.left_index, left_first);
        } else if enter_left {
            node = n.left_index;
        } else if enter_right {
            node = n.right_index;
        } else {
            if sp == 0u {
                break;
            }
            sp -= 1u;
            node = stack[sp];
        }
    }
#endif
    return hit;
}
