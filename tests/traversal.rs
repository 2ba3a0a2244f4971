//! GPU traversal against CPU brute force in f64, on a 20k-triangle closed mesh (also 2 km from
//! the origin), an axis-aligned box on the node grid and a two-level scene of rotated, scaled
//! instances, including rays through shared edges and vertices, which a watertight test must
//! never let through.

use crate::common::{
    GPU, Rng, merge_static, scene_features, set_axis_copies, spawn_mesh, test_app,
};
use bevy::math::DVec3;
use bevy::prelude::*;
use bevy_path_tracer::diagnostics::{RayHit, cast_rays};
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::testing::InstanceLevel;
use bevy_path_tracer::testing::MeshGeometry;

/// A placed mesh in world space, for the CPU reference.
struct WorldMesh {
    entity: Entity,
    triangles: Vec<[DVec3; 3]>,
}

fn world_mesh(entity: Entity, mesh: &Mesh, transform: &Transform) -> WorldMesh {
    let g = MeshGeometry::from_mesh(mesh).unwrap();
    let m = transform.to_matrix().as_dmat4();
    let triangles = g
        .triangles
        .iter()
        .map(|t| t.map(|i| m.transform_point3(g.positions[i as usize].as_dvec3())))
        .collect();
    WorldMesh { entity, triangles }
}

/// Möller–Trumbore in f64 with inclusive edges: the reference closest t.
fn intersect(o: DVec3, d: DVec3, [a, b, c]: [DVec3; 3]) -> Option<f64> {
    let e1 = b - a;
    let e2 = c - a;
    let p = d.cross(e2);
    let det = e1.dot(p);
    if det.abs() < 1e-300 {
        return None;
    }
    let s = o - a;
    let u = s.dot(p) / det;
    let q = s.cross(e1);
    let v = d.dot(q) / det;
    let t = e2.dot(q) / det;
    (u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > 0.0).then_some(t)
}

/// All hits of a ray within a relative `window` of the closest one: more than one means the ray
/// passes through a shared edge or vertex, and any of them is a correct answer.
fn reference(scene: &[WorldMesh], o: Vec3, d: Vec3, window: f64) -> Vec<(Entity, u32, f64)> {
    let (o, d) = (o.as_dvec3(), d.as_dvec3());
    let mut hits = Vec::new();
    for m in scene {
        for (i, t) in m.triangles.iter().enumerate() {
            if let Some(t) = intersect(o, d, *t) {
                hits.push((m.entity, i as u32, t));
            }
        }
    }
    let Some(best) = hits.iter().map(|h| h.2).reduce(f64::min) else {
        return hits;
    };
    hits.retain(|h| h.2 <= best * (1.0 + window));
    hits
}

fn check(scene: &[WorldMesh], rays: &[(Vec3, Vec3, f32)], gpu: &[Option<RayHit>], must_hit: bool) {
    assert_eq!(rays.len(), gpu.len());
    let mut failures = Vec::new();
    for (k, (ray, hit)) in rays.iter().zip(gpu).enumerate() {
        let candidates = reference(scene, ray.0, ray.1, 1e-5);
        match (hit, candidates.first()) {
            (None, None) => assert!(!must_hit),
            (Some(h), Some(&(_, _, best))) => {
                let t_ok = ((h.t as f64 - best) / best).abs() < 1e-4;
                let id_ok = candidates
                    .iter()
                    .any(|c| c.0 == h.entity && c.1 == h.triangle);
                if !t_ok || !id_ok {
                    failures.push(format!("ray {k}: gpu {h:?}, reference {candidates:?}"));
                }
            }
            (h, r) => failures.push(format!("ray {k}: gpu {h:?}, reference {r:?}")),
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} rays disagree, first: {:?}",
        failures.len(),
        rays.len(),
        &failures[..failures.len().min(5)]
    );
}

/// Rays in random directions from random points within half the radius of a unit sphere about
/// `centre`: inside a closed mesh around it, every one must hit.
fn rays_from_inside(rng: &mut Rng, centre: Vec3, n: usize) -> Vec<(Vec3, Vec3, f32)> {
    (0..n)
        .map(|_| {
            let o = centre + rng.unit_vector() * 0.5 * rng.f32();
            (o, rng.unit_vector(), 1e30)
        })
        .collect()
}

/// Rays from each origin through every vertex and every edge midpoint of `mesh`, placed at
/// `offset`: the shared edges and vertices where a non-watertight test leaks. Any triangle that
/// touches the aimed-at vertex or edge is a correct answer, at the distance of the aimed-at
/// point.
fn assert_edge_rays_hit(app: &mut App, mesh: &Mesh, offset: Vec3, origins: &[Vec3]) {
    let g = MeshGeometry::from_mesh(mesh).unwrap();
    let mut aimed = Vec::new();
    for tri in &g.triangles {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            let (pa, pb) = (g.positions[a as usize], g.positions[b as usize]);
            aimed.push((offset + pa, vec![a]));
            aimed.push((offset + 0.5 * (pa + pb), vec![a, b]));
        }
    }
    for &origin in origins {
        let rays: Vec<_> = aimed
            .iter()
            .map(|(p, _)| (origin, (*p - origin).normalize(), 1e30))
            .collect();
        let hits = cast_rays(app, &rays).unwrap();
        for (k, ((p, touching), hit)) in aimed.iter().zip(&hits).enumerate() {
            let h = hit.unwrap_or_else(|| {
                panic!("edge ray {k} from {origin} towards {p} leaked through the mesh")
            });
            let tri = g.triangles[h.triangle as usize];
            // A vertex shared by several triangles is reached by rays aimed at it through any of
            // them, so compare positions, not indices (a cube's faces do not share vertices).
            let at = |v: u32| g.positions[v as usize];
            assert!(
                touching
                    .iter()
                    .all(|&v| tri.iter().any(|&w| at(w) == at(v))),
                "edge ray {k} from {origin} hit triangle {tri:?}, which does not touch {touching:?}"
            );
            // The aimed-at midpoint is rounded to f32, which far from the origin puts it up to
            // an ulp of its coordinates off the edge.
            let dist = (*p - origin).length();
            let aim = 2.0 * f32::EPSILON * p.abs().max_element();
            assert!(
                (h.t - dist).abs() < 1e-4 * dist + aim,
                "edge ray {k} from {origin}: t {} vs {dist}",
                h.t
            );
        }
    }
}

/// A cube of side 2 about the origin, each face an `n` × `n` grid of quads, the faces' vertices
/// not shared between faces (as a mesh with per-face normals has them).
fn grid_cube(n: u32) -> Mesh {
    let mut positions = Vec::new();
    let mut indices = Vec::new();
    for axis in 0..3 {
        for side in [-1.0f32, 1.0] {
            let base = positions.len() as u32;
            for i in 0..=n {
                for j in 0..=n {
                    let (u, v) = (
                        2.0 * i as f32 / n as f32 - 1.0,
                        2.0 * j as f32 / n as f32 - 1.0,
                    );
                    let mut p = [0.0; 3];
                    p[axis] = side;
                    p[(axis + 1) % 3] = u;
                    p[(axis + 2) % 3] = v;
                    positions.push(p);
                }
            }
            for i in 0..n {
                for j in 0..n {
                    let a = base + i * (n + 1) + j;
                    let (b, c, d) = (a + n + 1, a + 1, a + n + 2);
                    indices.extend_from_slice(&[a, b, c, c, b, d]);
                }
            }
        }
    }
    Mesh::new(
        bevy::mesh::PrimitiveTopology::TriangleList,
        bevy::asset::RenderAssetUsages::default(),
    )
    .with_inserted_attribute(Mesh::ATTRIBUTE_POSITION, positions)
    .with_inserted_indices(bevy::mesh::Indices::U32(indices))
    .with_computed_smooth_normals()
}

#[test]
fn closed_mesh_matches_brute_force_and_never_leaks() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let mut t = test_app(
        UVec2::splat(8),
        Vec3::Z * 5.0,
        Vec3::ZERO,
        PathTracer::default(),
    );
    let mesh = Sphere::new(1.0).mesh().ico(16).unwrap();
    let transform = Transform::from_xyz(0.3, -0.2, 0.1);
    let (entity, _) = spawn_mesh(
        &mut t.app,
        mesh.clone(),
        StandardMaterial::default(),
        transform,
    );
    let scene = [world_mesh(entity, &mesh, &transform)];
    assert!(scene[0].triangles.len() >= 5000);
    let centre = transform.translation;

    let mut rng = Rng(1);
    let rays = rays_from_inside(&mut rng, centre, 4000);
    // Both forms of the triangle test: the vertices read in the ray's axis order from their
    // copies, and permuted per test from one copy.
    for copies in [true, false] {
        set_axis_copies(&mut t.app, copies);
        let hits = cast_rays(&mut t.app, &rays).unwrap();
        // One mesh: rays walk its BLAS without the instance tree, transformed into it.
        assert_eq!(scene_features(&t.app).instances, InstanceLevel::Single);
        check(&scene, &rays, &hits, true);
        assert_edge_rays_hit(&mut t.app, &mesh, centre, &[centre]);
    }
    set_axis_copies(&mut t.app, true);

    // From outside: a mix of hits and misses, and a t_max that cuts some hits off.
    let mut outside = Vec::new();
    for _ in 0..3000 {
        let o = centre + rng.unit_vector() * 3.0;
        let aim = centre + rng.unit_vector() * 1.3;
        outside.push((o, (aim - o).normalize(), 1e30));
    }
    let hits = cast_rays(&mut t.app, &outside).unwrap();
    check(&scene, &outside, &hits, false);
    let misses = hits.iter().filter(|h| h.is_none()).count();
    assert!(
        misses > 100 && misses < 2900,
        "{misses} misses: the test needs both"
    );
    let cut: Vec<_> = outside.iter().map(|&(o, d, _)| (o, d, 1.5)).collect();
    let cut_hits = cast_rays(&mut t.app, &cut).unwrap();
    for (h, full) in cut_hits.iter().zip(&hits) {
        match (h, full) {
            (Some(h), Some(f)) => assert_eq!(h.t, f.t),
            (None, Some(f)) => assert!(f.t >= 1.5),
            (Some(h), None) => panic!("t_max created a hit {h:?}"),
            (None, None) => {}
        }
    }
}

/// The closed mesh with its vertices 2 km from the origin in its own coordinates (as a large
/// world's geometry, or static instances merged into world space, has them), where only the
/// rounding of the input may limit the result, not the triangle test's arithmetic: the vertices
/// are translated to the ray's origin before anything else is computed, so t stays within 1e-4
/// of the f64 reference and shared edges stay closed.
#[test]
fn closed_mesh_far_from_the_origin_matches_brute_force_and_never_leaks() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let centre = Vec3::new(1536.25, -2047.5, 1023.75);
    let mut t = test_app(
        UVec2::splat(8),
        centre + Vec3::Z * 5.0,
        centre,
        PathTracer::default(),
    );
    let mut mesh = Sphere::new(1.0).mesh().ico(16).unwrap();
    mesh.translate_by(centre);
    let (entity, _) = spawn_mesh(
        &mut t.app,
        mesh.clone(),
        StandardMaterial::default(),
        Transform::IDENTITY,
    );
    let scene = [world_mesh(entity, &mesh, &Transform::IDENTITY)];
    let rays = rays_from_inside(&mut Rng(7), centre, 2000);
    for copies in [true, false] {
        set_axis_copies(&mut t.app, copies);
        let hits = cast_rays(&mut t.app, &rays).unwrap();
        // At the identity, rays go into the BLAS untransformed.
        assert_eq!(
            scene_features(&t.app).instances,
            InstanceLevel::SingleWorldSpace
        );
        check(&scene, &rays, &hits, true);
        assert_edge_rays_hit(&mut t.app, &mesh, Vec3::ZERO, &[centre]);
    }
}

/// An axis-aligned closed box whose vertices, edges and faces lie on the CWBVH's quantisation
/// grid (multiples of 1/8 in a power-of-two node), where a child box that is rounded or widened
/// too little lets a ray through the crack between two children.
#[test]
fn axis_aligned_box_on_the_grid_never_leaks() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let mut t = test_app(
        UVec2::splat(8),
        Vec3::Z * 5.0,
        Vec3::ZERO,
        PathTracer::default(),
    );
    let mesh = grid_cube(16);
    spawn_mesh(
        &mut t.app,
        mesh.clone(),
        StandardMaterial::default(),
        Transform::IDENTITY,
    );
    let origins = [
        Vec3::ZERO,
        Vec3::new(0.3, -0.55, 0.7),
        Vec3::new(-0.875, 0.25, -0.5),
    ];
    assert_edge_rays_hit(&mut t.app, &mesh, Vec3::ZERO, &origins);
    // Along the grid's lines, parallel to faces: rays that skim a face's quads exactly on their
    // edges must still reach the far wall.
    let mut rays = Vec::new();
    for k in -7..=7 {
        let c = k as f32 / 8.0;
        for axis in 0..3 {
            let mut o = [0.0; 3];
            let mut d = [0.0; 3];
            o[(axis + 1) % 3] = c;
            o[(axis + 2) % 3] = 1.0 - 1.0 / 64.0;
            d[axis] = 1.0;
            rays.push((Vec3::from_array(o), Vec3::from_array(d), 1e30));
        }
    }
    let hits = cast_rays(&mut t.app, &rays).unwrap();
    for (k, (ray, hit)) in rays.iter().zip(&hits).enumerate() {
        let h = hit.unwrap_or_else(|| panic!("grid ray {k} {ray:?} leaked"));
        assert!((h.t - 1.0).abs() < 1e-5, "grid ray {k} {ray:?}: t {}", h.t);
    }
}

#[test]
fn two_level_scene_matches_brute_force() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let mut t = test_app(
        UVec2::splat(8),
        Vec3::Z * 20.0,
        Vec3::ZERO,
        PathTracer::default(),
    );
    let torus = Torus::new(0.4, 1.0)
        .mesh()
        .minor_resolution(12)
        .major_resolution(24)
        .build();
    let sphere = Sphere::new(1.0).mesh().ico(3).unwrap();
    let torus_handle = t
        .app
        .world_mut()
        .resource_mut::<Assets<Mesh>>()
        .add(torus.clone());
    let material = t
        .app
        .world_mut()
        .resource_mut::<Assets<StandardMaterial>>()
        .add(StandardMaterial::default());
    let mut rng = Rng(2);
    let mut scene = Vec::new();
    // Instances of one mesh share its BLAS; rotations and non-uniform scales exercise the
    // object-space transforms and the normal matrix.
    for i in 0..12 {
        let transform = Transform {
            translation: Vec3::new(
                (i % 4) as f32 * 3.0 - 4.5,
                (i / 4) as f32 * 3.0 - 3.0,
                rng.f32() * 2.0 - 1.0,
            ),
            rotation: Quat::from_axis_angle(rng.unit_vector(), rng.f32() * 6.0),
            scale: Vec3::new(0.5 + rng.f32(), 0.5 + rng.f32(), 0.5 + rng.f32()),
        };
        let entity = t
            .app
            .world_mut()
            .spawn((
                Mesh3d(torus_handle.clone()),
                MeshMaterial3d(material.clone()),
                transform,
            ))
            .id();
        scene.push(world_mesh(entity, &torus, &transform));
    }
    for i in 0..3 {
        let transform = Transform::from_xyz(i as f32 * 4.0 - 4.0, 0.0, -3.0)
            .with_scale(Vec3::new(1.0, 2.0, 0.5));
        let (entity, _) = spawn_mesh(
            &mut t.app,
            sphere.clone(),
            StandardMaterial::default(),
            transform,
        );
        scene.push(world_mesh(entity, &sphere, &transform));
    }
    let mut rays = Vec::new();
    for _ in 0..4000 {
        let o = Vec3::new(rng.f32() * 16.0 - 8.0, rng.f32() * 12.0 - 6.0, 8.0);
        let aim = Vec3::new(
            rng.f32() * 12.0 - 6.0,
            rng.f32() * 9.0 - 4.5,
            rng.f32() * 4.0 - 4.0,
        );
        rays.push((o, (aim - o).normalize(), 1e30));
    }
    // Incoherent rays from inside the scene.
    for _ in 0..1000 {
        let o = Vec3::new(
            rng.f32() * 12.0 - 6.0,
            rng.f32() * 9.0 - 4.5,
            rng.f32() * 4.0 - 2.0,
        );
        rays.push((o, rng.unit_vector(), 1e30));
    }
    // Every instance through one merged BVH; every instance through its own under the instance
    // tree; then both at once, one sphere having moved out of the merged BVH (it would merge
    // back after standing still for a while).
    for (merging, merged) in [(true, 15), (false, 0), (true, 14)] {
        if merged == 14 {
            let moved = Transform::from_xyz(-4.0, 0.5, -2.5).with_scale(Vec3::new(1.0, 2.0, 0.5));
            let entity = scene[12].entity;
            *t.app.world_mut().get_mut::<Transform>(entity).unwrap() = moved;
            scene[12] = world_mesh(entity, &sphere, &moved);
        }
        merge_static(&mut t.app, merging, merged);
        let hits = cast_rays(&mut t.app, &rays).unwrap();
        // All merged, the tree has one leaf and is skipped; otherwise it is walked.
        // The merged BLAS is in world space.
        let expected = if merged == 15 {
            InstanceLevel::SingleWorldSpace
        } else {
            InstanceLevel::Tree
        };
        assert_eq!(scene_features(&t.app).instances, expected);
        check(&scene, &rays, &hits, false);
        let hit_count = hits.iter().filter(|h| h.is_some()).count();
        assert!(
            hit_count > 1500,
            "only {hit_count} hits: the scene is not exercised"
        );
        let stats_entities: std::collections::HashSet<_> =
            hits.iter().flatten().map(|h| h.entity).collect();
        assert!(
            stats_entities.len() >= 10,
            "rays reached only {} instances (merging {merging})",
            stats_entities.len()
        );
        assert!(
            scene[12..]
                .iter()
                .all(|m| stats_entities.contains(&m.entity)),
            "a sphere was never hit (merging {merging})"
        );
    }
}
