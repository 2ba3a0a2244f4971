use super::convert::leaf_counts;
use super::nodes::{CwbvhChild, cwbvh_child, cwbvh_child_box, for_each_leaf_hit};
use super::tlas::EMPTY_CHILD_POSITION;
use super::*;
use obvhs::{bvh2::node::Bvh2Node, ploc::PlocBuilder};

fn random_geometry(n: usize, seed: u64) -> MeshGeometry {
    let mut state = seed;
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 40) as f32) / (1u64 << 24) as f32
    };
    let mut g = MeshGeometry::default();
    for t in 0..n {
        let c = Vec3::new(next(), next(), next()) * 10.0;
        for _ in 0..3 {
            g.positions
                .push(c + Vec3::new(next(), next(), next()) - 0.5);
            g.normals.push(Vec3::Z);
            g.uvs.push(Vec2::ZERO);
        }
        let b = 3 * t as u32;
        g.triangles.push([b, b + 1, b + 2]);
    }
    g
}

fn all_presets() -> [BvhBuildParams; 6] {
    [
        BvhBuildParams::fastest_build(),
        BvhBuildParams::very_fast_build(),
        BvhBuildParams::fast_build(),
        BvhBuildParams::medium_build(),
        BvhBuildParams::slow_build(),
        BvhBuildParams::very_slow_build(),
    ]
}

/// Every triangle is reachable exactly once through the CWBVH (or, with spatial splits, at
/// least once), and every quantised leaf box, as the shader widens it, contains its
/// triangles.
#[test]
fn blas_covers_every_triangle_under_every_preset() {
    for (p, params) in all_presets().into_iter().enumerate() {
        for (n, parallel) in [1, 2, 3, 17, 1000, 3000]
            .into_iter()
            .flat_map(|n| [(n, 0), (n, usize::MAX)])
        {
            let g = random_geometry(n, 7 + n as u64);
            let blas = build_blas_converting(&g, params, parallel).unwrap();
            let mut seen = vec![0u32; n];
            let mut stack = vec![0u32];
            while let Some(i) = stack.pop() {
                let node = blas.nodes[i as usize];
                for slot in 0..8 {
                    let (lo, hi) = cwbvh_child_box(&node, slot);
                    match cwbvh_child(&node, slot) {
                        CwbvhChild::Empty => {}
                        CwbvhChild::Inner(c) => stack.push(c),
                        CwbvhChild::Leaf { first, count } => {
                            for k in first..first + count {
                                let t = blas.triangles[k as usize];
                                for v in [t.a, t.b, t.c] {
                                    for a in 0..3 {
                                        // Spatial splits clip boxes to the part of a triangle inside.
                                        if !params.pre_split {
                                            let x = v[a] as f64;
                                            assert!(x >= lo[a] && x <= hi[a], "preset {p}");
                                        }
                                    }
                                }
                                seen[blas.source_triangles[k as usize] as usize] += 1;
                            }
                        }
                    }
                }
            }
            assert!(
                seen.iter().all(|&c| c >= 1),
                "preset {p}, n {n}: unreachable triangle"
            );
            if !params.pre_split {
                assert!(seen.iter().all(|&c| c == 1), "preset {p}, n {n}: duplicate");
            }
            assert!(blas.depth <= BLAS_STACK_SIZE);
        }
    }
}

/// Closest hits through the CWBVH, with the shader's node test, equal brute force over all
/// triangles.
#[test]
fn blas_traversal_matches_brute_force() {
    let g = random_geometry(2000, 3);
    for (params, parallel) in all_presets()
        .into_iter()
        .flat_map(|p| [(p, 0), (p, usize::MAX)])
    {
        let blas = build_blas_converting(&g, params, parallel).unwrap();
        let mut state = 99u64;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 40) as f32) / (1u64 << 24) as f32 * 2.0 - 1.0
        };
        for _ in 0..500 {
            let o = Vec3::new(next(), next(), next()) * 8.0 + 5.0;
            let d = Vec3::new(next(), next(), next()).normalize_or(Vec3::X);
            let tri_t = |t: &[u32; 3]| {
                let [a, b, c] = t.map(|i| g.positions[i as usize]);
                moller_trumbore(o, d, a, b, c)
            };
            let brute = g
                .triangles
                .iter()
                .filter_map(tri_t)
                .fold(f32::INFINITY, f32::min);
            let mut best = f32::INFINITY;
            for_each_leaf_hit(&blas.nodes, o, d, f32::INFINITY, |first, count| {
                for k in first..first + count {
                    let s = blas.source_triangles[k as usize] as usize;
                    if let Some(t) = tri_t(&g.triangles[s]) {
                        best = best.min(t);
                    }
                }
            });
            assert_eq!(best, brute);
        }
    }
}

/// The surface-area cost of a CWBVH (child box areas weighted by what a ray entering them
/// pays: one node test, or one test per triangle), relative to its root's box.
fn sah_cost(nodes: &[GpuCwbvhNode]) -> f64 {
    let area = |(lo, hi): ([f64; 3], [f64; 3])| {
        let e = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
        e[0] * e[1] + e[1] * e[2] + e[2] * e[0]
    };
    let mut cost = 0.0;
    let mut root = ([f64::MAX; 3], [f64::MIN; 3]);
    for (i, n) in nodes.iter().enumerate() {
        for slot in 0..8 {
            let b = cwbvh_child_box(n, slot);
            match cwbvh_child(n, slot) {
                CwbvhChild::Empty => continue,
                CwbvhChild::Inner(_) => cost += area(b),
                CwbvhChild::Leaf { count, .. } => cost += area(b) * count as f64,
            }
            if i == 0 {
                for a in 0..3 {
                    root.0[a] = root.0[a].min(b.0[a]);
                    root.1[a] = root.1[a].max(b.1[a]);
                }
            }
        }
    }
    cost / area(root)
}

/// Converting in subtrees in parallel gives a tree as good as the whole-tree conversion.
#[test]
fn parallel_conversion_matches_the_serial_one() {
    let g = random_geometry(20_000, 11);
    let params = BvhBuildParams::medium_build();
    let serial = build_blas_converting(&g, params, usize::MAX).unwrap();
    let parallel = build_blas_converting(&g, params, 0).unwrap();
    let (a, b) = (sah_cost(&serial.nodes), sah_cost(&parallel.nodes));
    assert!(
        b <= a * 1.02,
        "SAH cost {b} against the serial conversion's {a}"
    );
    assert!(parallel.depth <= serial.depth + 1);
    let mut order = parallel.source_triangles.clone();
    order.sort();
    assert_eq!(order, (0..20_000).collect::<Vec<_>>());
}

/// The parallel leaf count agrees with a plain recursion on every node of a tree deeper
/// than its parallel levels.
#[test]
fn leaf_counts_match_a_recursive_count() {
    let g = random_geometry(20_000, 5);
    let tris = obvhs_triangles(&g);
    let bvh2 = PlocBuilder::with_capacity(tris.len()).build(
        obvhs::ploc::PlocSearchDistance::Medium,
        &tris,
        (0..tris.len() as u32).collect(),
        obvhs::ploc::SortPrecision::U64,
        3,
    );
    fn count(nodes: &[Bvh2Node], i: u32) -> u32 {
        let n = &nodes[i as usize];
        if n.is_leaf() {
            1
        } else {
            count(nodes, n.first_index) + count(nodes, n.first_index + 1)
        }
    }
    let counts = leaf_counts(&bvh2.nodes);
    assert_eq!(counts[0] as usize, tris.len());
    for (i, &c) in counts.iter().enumerate() {
        assert_eq!(c, count(&bvh2.nodes, i as u32), "node {i}");
    }
}

/// Every source triangle lands in the merged BLAS once, in world space, naming its source
/// and its leaf-order index there, inside the merged bounds and reachable from the root.
#[test]
fn merged_blas_holds_each_source_triangle_once_in_world_space() {
    let a = Arc::new(build_blas(&random_geometry(300, 3), BvhBuildParams::medium_build()).unwrap());
    let b = Arc::new(build_blas(&random_geometry(40, 4), BvhBuildParams::medium_build()).unwrap());
    let sources = [
        (
            a.clone(),
            Mat4::from_scale_rotation_translation(
                Vec3::new(1.0, -2.0, 0.5),
                Quat::from_rotation_y(0.7),
                Vec3::new(5.0, 0.0, 0.0),
            ),
        ),
        (b.clone(), Mat4::from_translation(Vec3::new(0.0, 3.0, -1.0))),
    ];
    let merged = build_merged_blas(&sources, BvhBuildParams::medium_build()).unwrap();
    assert_eq!(
        merged.triangles.len(),
        a.triangles.len() + b.triangles.len()
    );
    let mut seen = [vec![0u32; a.triangles.len()], vec![0u32; b.triangles.len()]];
    for t in &merged.triangles {
        let (blas, m) = &sources[t.index_a as usize];
        let s = blas.triangles[t.index_b as usize];
        seen[t.index_a as usize][t.index_b as usize] += 1;
        for (got, want) in [(t.a, s.a), (t.b, s.b), (t.c, s.c)] {
            let want = m.transform_point3(Vec3::from_array(want));
            assert!(
                Vec3::from_array(got).distance(want) < 1e-5,
                "{got:?} vs {want}"
            );
            assert!(want.cmpge(merged.bounds_min).all() && want.cmple(merged.bounds_max).all());
        }
    }
    assert!(seen.iter().flatten().all(|&n| n == 1));
    let mut reached = 0;
    let mut stack = vec![0u32];
    while let Some(i) = stack.pop() {
        let n = &merged.nodes[i as usize];
        for slot in 0..8 {
            match cwbvh_child(n, slot) {
                CwbvhChild::Inner(c) => stack.push(c),
                CwbvhChild::Leaf { count, .. } => reached += count,
                CwbvhChild::Empty => {}
            }
        }
    }
    assert_eq!(reached as usize, merged.triangles.len());
}

#[test]
fn tlas_orders_every_instance_once() {
    assert_eq!(build_tlas(&[]).unwrap().order.len(), 0);
    let bounds: Vec<_> = (0..100)
        .map(|i| {
            let c = Vec3::new(i as f32, (i * 7 % 13) as f32, 0.0);
            (c - 0.5, c + 0.5)
        })
        .collect();
    let tlas = build_tlas(&bounds).unwrap();
    let mut order = tlas.order.clone();
    order.sort();
    assert_eq!(order, (0..100).collect::<Vec<_>>());
    let one = build_tlas(&bounds[..1]).unwrap();
    assert_eq!(one.nodes.len(), 1);
    assert_eq!(one.nodes[0].left_count, 1);
    assert_eq!(one.nodes[0].right_min, [EMPTY_CHILD_POSITION; 3]);
}

fn moller_trumbore(o: Vec3, d: Vec3, a: Vec3, b: Vec3, c: Vec3) -> Option<f32> {
    let e1 = b - a;
    let e2 = c - a;
    let p = d.cross(e2);
    let det = e1.dot(p);
    if det.abs() < 1e-12 {
        return None;
    }
    let s = o - a;
    let u = s.dot(p) / det;
    let q = s.cross(e1);
    let v = d.dot(q) / det;
    let t = e2.dot(q) / det;
    (u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > 0.0).then_some(t)
}
