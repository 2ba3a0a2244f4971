// tray_racing's software-traversal shader (rt_gpu_software.hlsl, rt_gpu_software_query.hlsl and
// sampling.hlsl at 8f58925) written in WGSL line for line, with the same bindings, so that the
// same harness runs the same algorithm as Slang compiles it and as naga compiles it.
// Experiment only; not part of the crate.

const F32_MAX: f32 = 3.402823466e38;
const F32_EPSILON: f32 = 1.1920929e-7;
const M_TAU: f32 = 6.28318530717958647692528676655900577;
const RT_VGPR_STACK_SIZE: i32 = 5;
const RT_LDS_STACK_SIZE: i32 = 4;
const RT_LDS_STACK_GROUP_SIZE: u32 = 64u;

struct ViewUniform {
    view_inv: mat4x4<f32>,
    proj_inv: mat4x4<f32>,
    cam_eye: vec3<f32>,
    cam_exposure: f32,
    tlas_start: u32,
}

struct PackedBlBvhNode {
    data: array<vec4<u32>, 5>,
}

struct PackedTriangle {
    v: array<f32, 3>,
    e: array<u32, 3>,
}

@group(0) @binding(1) var<uniform> view: ViewUniform;
@group(0) @binding(2) var output_texture: texture_storage_2d<rgba8unorm, write>;
@group(0) @binding(3) var<storage, read> rt_bl_bvh: array<PackedBlBvhNode>;
@group(0) @binding(6) var<storage, read> rt_triangles: array<PackedTriangle>;
#ifdef OUR_INST
@group(0) @binding(4) var<storage, read> inst_dummy: array<vec4<f32>>;
#endif
#ifdef COUNT_RAYS
@group(0) @binding(7) var<storage, read_write> next_task_index: array<atomic<u32>>;
#endif

var<workgroup> rt_lds_stack: array<vec2<u32>, 256>;
var<private> g_thread_index_within_group: u32;

fn uhash(a: u32, b: u32) -> u32 {
    var x = (a * 1597334673u) ^ (b * 3812015801u);
    x = x ^ (x >> 16u);
    x *= 0x7feb352du;
    x = x ^ (x >> 15u);
    x *= 0x846ca68bu;
    x = x ^ (x >> 16u);
    return x;
}

fn unormf(n: u32) -> f32 {
    return f32(n) * (1.0 / f32(0xffffffffu));
}

fn hash_noise(ufrag_coord: vec2<u32>, frame: u32) -> f32 {
    return unormf(uhash(ufrag_coord.x, (ufrag_coord.y << 11u) + frame));
}

fn cosine_sample_hemisphere(urand: vec2<f32>) -> vec3<f32> {
    let r = sqrt(urand.x);
    let theta = urand.y * M_TAU;
    return vec3(r * cos(theta), r * sin(theta), sqrt(max(0.0, 1.0 - urand.x)));
}

fn build_orthonormal_basis(n: vec3<f32>) -> mat3x3<f32> {
    let s = select(-1.0, 1.0, n.z >= 0.0);
    let a = -1.0 / (s + n.z);
    let b = n.x * n.y * a;
    let b1 = vec3(1.0 + s * n.x * n.x * a, s * b, -s * n.x);
    let b2 = vec3(b, s + n.y * n.y * a, -n.y);
    // HLSL's float3x3(...) takes rows; as columns these are b1, b2, n.
    return mat3x3(b1, b2, n);
}

struct Ray {
    direction: vec3<f32>,
    origin: vec3<f32>,
}

struct Triangle {
    v: vec3<f32>,
    e1: vec3<f32>,
    e2: vec3<f32>,
}

fn unpack_triangle(tri: PackedTriangle) -> Triangle {
    var res: Triangle;
    res.v = vec3(tri.v[0], tri.v[1], tri.v[2]);
    let ex = unpack2x16float(tri.e[0]);
    let ey = unpack2x16float(tri.e[1]);
    let ez = unpack2x16float(tri.e[2]);
    res.e1 = vec3(ex.y, ey.y, ez.y);
    res.e2 = vec3(ex.x, ey.x, ez.x);
    return res;
}

struct TriHit {
    hit: bool,
    t: f32,
    barycentric: vec2<f32>,
}

fn intersect_ray_tri(ray: Ray, tri: Triangle, t: f32) -> TriHit {
    let e1 = -tri.e1;
    let e2 = tri.e2;
    let ng = cross(e1, e2);
    let c = tri.v - ray.origin;
    let r = cross(ray.direction, c);
    let inv_det = 1.0 / dot(ng, ray.direction);
    let u = dot(r, e2) * inv_det;
    let v = dot(r, e1) * inv_det;
    let w = 1.0 - u - v;
    let hit = bitcast<u32>(u) | bitcast<u32>(v) | bitcast<u32>(w);
    var out = TriHit(false, t, vec2(0.0));
    if inv_det != 0.0 && (hit & 0x80000000u) == 0u {
        let tt = dot(ng, c) * inv_det;
        if tt >= 0.0 && tt <= t {
            out = TriHit(true, tt, vec2(u, v));
        }
    }
    return out;
}

#ifdef TRI_WT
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

/// Returns (t, barycentric b, barycentric c) of a hit closer than `t_max`, or t = F32_MAX. Both windings count as hits.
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
    let u = cx * by - cy * bx;
    let v = ax * cy - ay * cx;
    let w = bx * ay - by * ax;
    if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
        return vec3(F32_MAX, 0.0, 0.0);
    }
    let det = u + v + w;
    if det == 0.0 {
        return vec3(F32_MAX, 0.0, 0.0);
    }
    let az = dot(a, r.row_z);
    let bz = dot(b, r.row_z);
    let cz = dot(c, r.row_z);
    let t_scaled = u * az + v * bz + w * cz;
    // Compare t against (0, t_max) before dividing, with det's sign folded in.
    let s = select(1.0, -1.0, det < 0.0);
    if t_scaled * s <= 0.0 || t_scaled * s >= t_max * abs(det) {
        return vec3(F32_MAX, 0.0, 0.0);
    }
    let inv_det = 1.0 / det;
    return vec3(t_scaled * inv_det, v * inv_det, w * inv_det);
}

#endif

struct BvhStack {
    items: array<vec2<u32>, 5>,
    size: i32,
}

fn lds_index(i: i32) -> u32 {
    return g_thread_index_within_group + u32(i) * RT_LDS_STACK_GROUP_SIZE;
}

fn stack_push(s: ptr<function, BvhStack>, item: vec2<u32>) {
    if (*s).size >= RT_VGPR_STACK_SIZE {
        rt_lds_stack[lds_index((*s).size - RT_VGPR_STACK_SIZE)] = item;
        (*s).size += 1;
        return;
    }
    (*s).items[(*s).size] = item;
    (*s).size += 1;
}

fn stack_pop(s: ptr<function, BvhStack>) -> vec2<u32> {
    (*s).size -= 1;
    if (*s).size >= RT_VGPR_STACK_SIZE {
        return rt_lds_stack[lds_index((*s).size - RT_VGPR_STACK_SIZE)];
    }
    return (*s).items[(*s).size];
}

fn extract_byte(x: u32, b: u32) -> u32 {
    return (x >> (b * 8u)) & 0xffu;
}

fn max4(a: f32, b: f32, c: f32, d: f32) -> f32 {
    return max(max(max(a, b), c), d);
}

fn min4(a: f32, b: f32, c: f32, d: f32) -> f32 {
    return min(min(min(a, b), c), d);
}

#ifdef OUR_SHELL
#import bevy_path_tracer::rng::{rng_seed, rand_vec2}
#import bevy_path_tracer::sampling::{orthonormal_basis, sample_cosine_hemisphere}
fn offset_ray_origin(p: vec3<f32>, n: vec3<f32>) -> vec3<f32> {
    let origin = 1.0 / 32.0;
    let int_scale = 256.0;
    let largest = max(max(abs(p.x), abs(p.y)), abs(p.z));
    let float_scale = max(1.0 / 65536.0, largest * (int_scale / 8388608.0));
    let of_i = vec3<i32>(int_scale * n);
    let p_i = bitcast<vec3<f32>>(bitcast<vec3<i32>>(p) + select(of_i, -of_i, p < vec3(0.0)));
    return select(p_i, p + float_scale * n, abs(p) < vec3(origin));
}
#endif

#ifdef UNROLL
fn slot_hits(x_min: u32, x_max: u32, y_min: u32, y_max: u32, z_min: u32, z_max: u32, j: u32, dir_inv: vec3<f32>, org: vec3<f32>, max_distance: f32, child_bits4: u32, bit_index4: u32) -> u32 {
    var tmin3 = vec3(f32(extract_byte(x_min, j)), f32(extract_byte(y_min, j)), f32(extract_byte(z_min, j)));
    var tmax3 = vec3(f32(extract_byte(x_max, j)), f32(extract_byte(y_max, j)), f32(extract_byte(z_max, j)));
    tmin3 = tmin3 * dir_inv + org;
    tmax3 = tmax3 * dir_inv + org;
    let tmin = max4(tmin3.x, tmin3.y, tmin3.z, 0.0001);
    let tmax = min4(tmax3.x, tmax3.y, tmax3.z, max_distance);
    return select(0u, extract_byte(child_bits4, j) << extract_byte(bit_index4, j), tmin <= tmax);
}

fn half_hits(meta4: u32, q_lo_x: u32, q_hi_x: u32, q_lo_y: u32, q_hi_y: u32, q_lo_z: u32, q_hi_z: u32, ray: Ray, oct_inv4: u32, dir_inv: vec3<f32>, org: vec3<f32>, max_distance: f32) -> u32 {
    let is_inner4 = (meta4 & (meta4 << 1u)) & 0x10101010u;
    let inner_mask4 = (is_inner4 >> 4u) * 0xffu;
    let bit_index4 = (meta4 ^ (oct_inv4 & inner_mask4)) & 0x1f1f1f1fu;
    let child_bits4 = (meta4 >> 5u) & 0x07070707u;
    let x_min = select(q_lo_x, q_hi_x, ray.direction.x < 0.0);
    let x_max = select(q_hi_x, q_lo_x, ray.direction.x < 0.0);
    let y_min = select(q_lo_y, q_hi_y, ray.direction.y < 0.0);
    let y_max = select(q_hi_y, q_lo_y, ray.direction.y < 0.0);
    let z_min = select(q_lo_z, q_hi_z, ray.direction.z < 0.0);
    let z_max = select(q_hi_z, q_lo_z, ray.direction.z < 0.0);
    return slot_hits(x_min, x_max, y_min, y_max, z_min, z_max, 0u, dir_inv, org, max_distance, child_bits4, bit_index4)
        | slot_hits(x_min, x_max, y_min, y_max, z_min, z_max, 1u, dir_inv, org, max_distance, child_bits4, bit_index4)
        | slot_hits(x_min, x_max, y_min, y_max, z_min, z_max, 2u, dir_inv, org, max_distance, child_bits4, bit_index4)
        | slot_hits(x_min, x_max, y_min, y_max, z_min, z_max, 3u, dir_inv, org, max_distance, child_bits4, bit_index4);
}
#endif

fn cwbvh_node_intersect(ray: Ray, oct_inv4: u32, max_distance: f32, node: PackedBlBvhNode) -> u32 {
    let p = bitcast<vec3<f32>>(node.data[0].xyz);
    let e_imask = node.data[0].w;
    let e_x = extract_byte(e_imask, 0u);
    let e_y = extract_byte(e_imask, 1u);
    let e_z = extract_byte(e_imask, 2u);
    let adjusted_ray_dir_inv = vec3(bitcast<f32>(e_x << 23u), bitcast<f32>(e_y << 23u), bitcast<f32>(e_z << 23u)) / ray.direction;
    let adjusted_ray_origin = (p - ray.origin) / ray.direction;
#ifdef UNROLL
    return half_hits(node.data[1].z, node.data[2].x, node.data[2].z, node.data[3].x, node.data[3].z, node.data[4].x, node.data[4].z, ray, oct_inv4, adjusted_ray_dir_inv, adjusted_ray_origin, max_distance)
        | half_hits(node.data[1].w, node.data[2].y, node.data[2].w, node.data[3].y, node.data[3].w, node.data[4].y, node.data[4].w, ray, oct_inv4, adjusted_ray_dir_inv, adjusted_ray_origin, max_distance);
#else
    var hit_mask = 0u;
    for (var i = 0; i < 2; i++) {
        let meta4 = select(node.data[1].w, node.data[1].z, i == 0);
        let is_inner4 = (meta4 & (meta4 << 1u)) & 0x10101010u;
        let inner_mask4 = (is_inner4 >> 4u) * 0xffu;
        let bit_index4 = (meta4 ^ (oct_inv4 & inner_mask4)) & 0x1f1f1f1fu;
        let child_bits4 = (meta4 >> 5u) & 0x07070707u;
        let q_lo_x = select(node.data[2].y, node.data[2].x, i == 0);
        let q_hi_x = select(node.data[2].w, node.data[2].z, i == 0);
        let q_lo_y = select(node.data[3].y, node.data[3].x, i == 0);
        let q_hi_y = select(node.data[3].w, node.data[3].z, i == 0);
        let q_lo_z = select(node.data[4].y, node.data[4].x, i == 0);
        let q_hi_z = select(node.data[4].w, node.data[4].z, i == 0);
        let x_min = select(q_lo_x, q_hi_x, ray.direction.x < 0.0);
        let x_max = select(q_hi_x, q_lo_x, ray.direction.x < 0.0);
        let y_min = select(q_lo_y, q_hi_y, ray.direction.y < 0.0);
        let y_max = select(q_hi_y, q_lo_y, ray.direction.y < 0.0);
        let z_min = select(q_lo_z, q_hi_z, ray.direction.z < 0.0);
        let z_max = select(q_hi_z, q_lo_z, ray.direction.z < 0.0);
        for (var j = 0u; j < 4u; j++) {
            var tmin3 = vec3(f32(extract_byte(x_min, j)), f32(extract_byte(y_min, j)), f32(extract_byte(z_min, j)));
            var tmax3 = vec3(f32(extract_byte(x_max, j)), f32(extract_byte(y_max, j)), f32(extract_byte(z_max, j)));
            tmin3 = tmin3 * adjusted_ray_dir_inv + adjusted_ray_origin;
            tmax3 = tmax3 * adjusted_ray_dir_inv + adjusted_ray_origin;
            let tmin = max4(tmin3.x, tmin3.y, tmin3.z, 0.0001);
            let tmax = min4(tmax3.x, tmax3.y, tmax3.z, max_distance);
            if tmin <= tmax {
                hit_mask |= extract_byte(child_bits4, j) << extract_byte(bit_index4, j);
            }
        }
    }
    return hit_mask;
#endif
}

#ifdef OUR_NODE
const SLAB_EXIT_SCALE: f32 = 1.0000004;
#ifdef PAD_CELLS
// The widening as 2^-PAD_CELLS of a cell instead of 1/16.
const CWBVH_PAD: f32 = 1.0 / f32(1u << #{PAD_CELLS}u);
#else
const CWBVH_PAD: f32 = 0.0625;
#endif
fn safe_inverse(d: vec3<f32>) -> vec3<f32> {
    let tiny = vec3(1e-30);
    return 1.0 / select(d, tiny, abs(d) < tiny);
}
fn byte_values(w: u32) -> vec4<f32> {
    let bytes = (vec4(w) >> vec4(0u, 8u, 16u, 24u)) & vec4(0xffu);
#ifdef I2F_BYTES
    return vec4<f32>(bytes);
#else
    return bitcast<vec4<f32>>(bytes | vec4(0x4b000000u)) - vec4(8388608.0);
#endif
}
fn our_node_intersect(node: PackedBlBvhNode, o: vec3<f32>, inv_d: vec3<f32>, oct_inv4: u32, t_max: f32) -> u32 {
    let e_imask = node.data[0].w;
    let cell = bitcast<vec3<f32>>(((vec3(e_imask) >> vec3(0u, 8u, 16u)) & vec3(0xffu)) << vec3(23u));
    let scale = cell * inv_d;
    let offset = (bitcast<vec3<f32>>(node.data[0].xyz) - o) * inv_d;
#ifdef NO_PAD
    let pad = vec3(0.0);
#else
    let pad = CWBVH_PAD * abs(scale);
#endif
    let near_offset = offset - pad;
    let far_offset = offset + pad;
    let negative = inv_d < vec3(0.0);
    let min_x = node.data[2].xy;
    let max_x = node.data[2].zw;
    let min_y = node.data[3].xy;
    let max_y = node.data[3].zw;
    let min_z = node.data[4].xy;
    let max_z = node.data[4].zw;
    var hits = 0u;
    for (var half = 0u; half < 2u; half += 1u) {
        let child_meta = node.data[1].zw[half];
        let near_x = byte_values(select(min_x[half], max_x[half], negative.x));
        let far_x = byte_values(select(max_x[half], min_x[half], negative.x));
        let near_y = byte_values(select(min_y[half], max_y[half], negative.y));
        let far_y = byte_values(select(max_y[half], min_y[half], negative.y));
        let near_z = byte_values(select(min_z[half], max_z[half], negative.z));
        let far_z = byte_values(select(max_z[half], min_z[half], negative.z));
        let t_near = max(
            max(near_x * scale.x + near_offset.x, near_y * scale.y + near_offset.y),
            max(near_z * scale.z + near_offset.z, vec4(0.0)),
        );
        let t_far = min(
#ifdef NO_SCALE
            min(min(far_x * scale.x + far_offset.x, far_y * scale.y + far_offset.y), far_z * scale.z + far_offset.z),
#else
            min(min(far_x * scale.x + far_offset.x, far_y * scale.y + far_offset.y), far_z * scale.z + far_offset.z) * SLAB_EXIT_SCALE,
#endif
            vec4(t_max),
        );
        let entered = t_near <= t_far;
        let inner = ((child_meta & (child_meta << 1u)) & 0x10101010u) >> 4u;
        let bit_index = (child_meta ^ (oct_inv4 & (inner * 0xffu))) & 0x1f1f1f1fu;
        let child_bits = (child_meta >> 5u) & 0x07070707u;
#ifdef NODE_SELECT
        // The four slots as one vector select, with no bool vector indexed by the loop counter.
        let bits = (vec4(child_bits) >> vec4(0u, 8u, 16u, 24u)) & vec4(0xffu);
        let at = (vec4(bit_index) >> vec4(0u, 8u, 16u, 24u)) & vec4(0xffu);
        let slot_hits = select(vec4(0u), bits << at, entered);
        hits |= (slot_hits.x | slot_hits.y) | (slot_hits.z | slot_hits.w);
#else
        for (var j = 0u; j < 4u; j += 1u) {
            if entered[j] {
                hits |= ((child_bits >> (8u * j)) & 0xffu) << ((bit_index >> (8u * j)) & 0xffu);
            }
        }
#endif
    }
    return hits;
}
#endif

fn ray_get_octant_inv4(dir: vec3<f32>) -> u32 {
    return select(0x04040404u, 0u, dir.x < 0.0) | select(0x02020202u, 0u, dir.y < 0.0) | select(0x01010101u, 0u, dir.z < 0.0);
}

struct RtOutput {
    primitive_id: u32,
    t: f32,
}

fn traverse_bvh(ray_in: Ray, hit: ptr<function, RtOutput>) -> bool {
    var ray = ray_in;
#ifdef OUR_INST
    // The instance's transform and offsets, read per ray as ours reads instance 0 (zeros here,
    // so the transform is the identity and the offsets 0).
    let q = inst_dummy[0];
    let m0 = vec4(1.0, 0.0, 0.0, 0.0) + q;
    let m1 = vec4(0.0, 1.0, 0.0, 0.0) + q.yzwx;
    let m2 = vec4(0.0, 0.0, 1.0, 0.0) + q.zwxy;
    let node_offset = bitcast<u32>(q.w);
    let tri_offset = bitcast<u32>(q.z);
    let h4 = vec4(ray_in.origin, 1.0);
    ray.origin = vec3(dot(m0, h4), dot(m1, h4), dot(m2, h4));
    ray.direction = vec3(dot(m0.xyz, ray_in.direction), dot(m1.xyz, ray_in.direction), dot(m2.xyz, ray_in.direction));
#else
    let node_offset = 0u;
    let tri_offset = 0u;
#endif
    let d_raw = ray.direction;
    ray.direction = select(ray.direction, vec3(F32_EPSILON), ray.direction == vec3(0.0));
    var stack: BvhStack;
    let oct_inv4 = ray_get_octant_inv4(ray.direction);
#ifdef OUR_NODE
    let inv_d = safe_inverse(d_raw);
#endif
#ifdef TRI_WT
    let wray = watertight_ray(ray.origin, d_raw);
#endif
#ifdef OUR_STACK
    var our_stack: array<vec2<u32>, 8>;
    var sp = 0u;
#endif
    var current_group = vec2(0u, 0x80000000u);
    var ray_t = F32_MAX;
    var triangle_id = -1;
    loop {
        var triangle_group: vec2<u32>;
        if (current_group.y & 0xff000000u) != 0u {
            let hits_imask = current_group.y;
            let child_index_offset = firstLeadingBit(hits_imask);
            let child_index_base = current_group.x;
            current_group.y &= ~(1u << child_index_offset);
            if (current_group.y & 0xff000000u) != 0u {
#ifdef OUR_STACK
                our_stack[sp] = current_group;
                sp = min(sp + 1u, 7u);
#else
                stack_push(&stack, current_group);
#endif
            }
            let slot_index = (child_index_offset - 24u) ^ (oct_inv4 & 0xffu);
            let relative_index = countOneBits(hits_imask & ~(0xffffffffu << slot_index));
            let child_node_index = child_index_base + relative_index;
            let node = rt_bl_bvh[node_offset + child_node_index];
#ifdef COUNT_RAYS
            // The counting build also counts the work: nodes visited, triangles tested.
            atomicAdd(&next_task_index[1], 1u);
#endif
#ifdef OUR_NODE
            let hitmask = our_node_intersect(node, ray.origin, inv_d, oct_inv4, ray_t);
#else
            let hitmask = cwbvh_node_intersect(ray, oct_inv4, ray_t, node);
#endif
            let imask = extract_byte(node.data[0].w, 3u);
            current_group.x = node.data[1].x;
            triangle_group.x = node.data[1].y;
            current_group.y = (hitmask & 0xff000000u) | imask;
            triangle_group.y = hitmask & 0x00ffffffu;
        } else {
            triangle_group = current_group;
            current_group = vec2(0u);
        }
        while triangle_group.y != 0u {
            let local_triangle_index = firstLeadingBit(triangle_group.y);
            triangle_group.y &= ~(1u << local_triangle_index);
            let global_triangle_index = triangle_group.x + local_triangle_index;
#ifdef COUNT_RAYS
            atomicAdd(&next_task_index[2], 1u);
#endif
            let tri = unpack_triangle(rt_triangles[tri_offset + global_triangle_index]);
#ifdef TRI_WT
            let w = intersect_triangle(wray, ray_t, tri.v, tri.v + tri.e2, tri.v + tri.e1);
            if w.x < ray_t {
                ray_t = w.x;
                triangle_id = i32(global_triangle_index);
            }
#else
            let h = intersect_ray_tri(ray, tri, ray_t);
            ray_t = h.t;
            if h.hit {
                triangle_id = i32(global_triangle_index);
            }
#endif
        }
        if (current_group.y & 0xff000000u) == 0u {
#ifdef OUR_STACK
            if sp == 0u {
                break;
            }
            sp -= 1u;
            current_group = our_stack[sp];
#else
            if stack.size == 0 {
                current_group.y = 0u;
                break;
            }
            current_group = stack_pop(&stack);
#endif
        }
    }
    if triangle_id != -1 && ray_t < (*hit).t {
        (*hit).t = ray_t;
        (*hit).primitive_id = u32(triangle_id);
        return true;
    }
    return false;
}

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) invocation_id: vec3<u32>, @builtin(local_invocation_index) idx_within_group: u32) {
    g_thread_index_within_group = idx_within_group;
    let target_size = textureDimensions(output_texture);
    let frag_coord = invocation_id.xy;
    var screen_uv = vec2<f32>(frag_coord) / vec2<f32>(target_size);
    screen_uv.y = 1.0 - screen_uv.y;
    let ndc = screen_uv * 2.0 - 1.0;
    let clip_pos = vec4(ndc, 1.0, 1.0);
    var vs = view.proj_inv * clip_pos;
    vs /= vs.w;
    var ray: Ray;
    ray.origin = view.cam_eye;
    ray.direction = normalize((view.view_inv * vs).xyz - view.cam_eye);
    var hit: RtOutput;
    hit.t = F32_MAX;
    let did_hit = traverse_bvh(ray, &hit);
    var col = vec3(1.0 / hit.t);
    if did_hit {
        let tri = unpack_triangle(rt_triangles[hit.primitive_id]);
#ifdef OUR_INST
        // Ours reads the instance again for the hit's normal, and transforms it.
        let q = inst_dummy[hit.primitive_id >> 31u];
        let g = cross(tri.e1, tri.e2);
        var n = normalize((vec3(1.0, 0.0, 0.0) + q.xyz) * g.x + (vec3(0.0, 1.0, 0.0) + q.yzw) * g.y + (vec3(0.0, 0.0, 1.0) + q.zwx) * g.z);
#else
        var n = normalize(cross(tri.e1, tri.e2));
#endif
        n = n * sign(dot(-ray.direction, n));
        col = n;
        var ao_ray: Ray;
#ifdef OUR_SHELL
        ao_ray.origin = offset_ray_origin(view.cam_eye + ray.direction * hit.t, n);
        var rng = rng_seed(frag_coord.y * target_size.x + frag_coord.x, 0u, bitcast<u32>(view.cam_exposure));
        ao_ray.direction = orthonormal_basis(n) * sample_cosine_hemisphere(rand_vec2(&rng));
#else
        ao_ray.origin = view.cam_eye + ray.direction * hit.t - ray.direction * 0.0001;
        let tangent_to_world = build_orthonormal_basis(n);
        let frame = bitcast<u32>(view.cam_exposure);
        ao_ray.direction = cosine_sample_hemisphere(vec2(hash_noise(frag_coord, frame), hash_noise(frag_coord, frame + 1024u)));
        ao_ray.direction = normalize(tangent_to_world * ao_ray.direction);
#endif
        var ao_hit: RtOutput;
        ao_hit.t = F32_MAX;
        let ao_did_hit = traverse_bvh(ao_ray, &ao_hit);
        if ao_did_hit {
            col = vec3(ao_hit.t / (1.0 + ao_hit.t));
        } else {
            col = vec3(1.0);
        }
    }
    col = pow(col, vec3(2.2));
#ifdef COUNT_RAYS
    atomicAdd(&next_task_index[0], select(1u, 2u, did_hit));
#endif
    textureStore(output_texture, frag_coord, vec4(col, 1.0));
}
