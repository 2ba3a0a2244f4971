//! Node and triangle tests per ray of tray_racing's workload (1080p camera rays and one
//! cosine-distributed ray from each hit), counted on the CPU by obvhs's own CWBVH traversal, for
//! obvhs's build presets and tray_racing's defaults (docs/notes/optimisation.md, "Where the gap
//! was"):
//!
//! ```text
//! bvh_quality ../../../shared/scenes/tray-cornell/cornell_box.obj x [STRIDE]
//! bvh_quality terrain 2048 [STRIDE]
//! ```
//!
//! STRIDE (default 2) traces every STRIDE-th pixel in each direction.
use glam::UVec2;
use obvhs::{
    BvhBuildParams, cwbvh::builder::build_cwbvh_from_tris, ploc::PlocSearchDistance, ray::Ray,
    triangle::Triangle,
};
use std::time::{Duration, Instant};
use traversal_model::{HEIGHT, WIDTH, Workload};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let work = Workload::from_args(&args);
    let tris = &work.tris;
    let stride: usize = args.get(3).map(|s| s.parse().unwrap()).unwrap_or(2);
    let tray = BvhBuildParams {
        ploc_search_distance: PlocSearchDistance::Medium,
        search_depth_threshold: 2,
        reinsertion_batch_ratio: 0.15,
        max_prims_per_leaf: 3,
        post_collapse_reinsertion_batch_ratio_multiplier: 0.0,
        collapse_traversal_cost: 1.0,
        ..BvhBuildParams::medium_build()
    };
    let presets: Vec<(&str, BvhBuildParams)> = vec![
        ("medium", BvhBuildParams::medium_build()),
        ("tray", tray),
        (
            "medium r0.15",
            BvhBuildParams {
                reinsertion_batch_ratio: 0.15,
                ..BvhBuildParams::medium_build()
            },
        ),
        (
            "medium r0.5",
            BvhBuildParams {
                reinsertion_batch_ratio: 0.5,
                ..BvhBuildParams::medium_build()
            },
        ),
        (
            "medium r1 sd32",
            BvhBuildParams {
                reinsertion_batch_ratio: 1.0,
                ploc_search_distance: PlocSearchDistance::VeryHigh,
                ..BvhBuildParams::medium_build()
            },
        ),
        (
            "slow nosplit",
            BvhBuildParams {
                pre_split: false,
                ..BvhBuildParams::slow_build()
            },
        ),
        ("slow", BvhBuildParams::slow_build()),
        ("very_slow", BvhBuildParams::very_slow_build()),
    ];
    println!(
        "| preset | build ms | nodes | refs | primary nodes/ray | primary tris/ray | ao nodes/ray | ao tris/ray | all nodes | all tris |"
    );
    for (name, p) in presets {
        let t0 = Instant::now();
        let bvh = build_cwbvh_from_tris(tris, p, &mut Duration::default());
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        let (mut pn, mut pt, mut an, mut at_, mut np, mut na) =
            (0u64, 0u64, 0u64, 0u64, 0u64, 0u64);
        for y in (0..HEIGHT).step_by(stride) {
            for x in (0..WIDTH).step_by(stride) {
                let ray = work.camera_ray(x, y);
                let (hit, nodes, tests) = trace(&bvh, tris, ray);
                pn += nodes;
                pt += tests;
                np += 1;
                if let Some((t, prim)) = hit {
                    let (_, nodes, tests) = trace(&bvh, tris, work.bounce_ray(&ray, t, prim, x, y));
                    an += nodes;
                    at_ += tests;
                    na += 1;
                }
            }
        }
        println!(
            "| {name} | {ms:.1} | {} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
            bvh.nodes.len(),
            bvh.primitive_indices.len(),
            pn as f64 / np as f64,
            pt as f64 / np as f64,
            an as f64 / na as f64,
            at_ as f64 / na as f64,
            (pn + an) as f64 / (np + na) as f64,
            (pt + at_) as f64 / (np + na) as f64
        );
    }
}

fn trace(
    bvh: &obvhs::cwbvh::CwBvh,
    tris: &[Triangle],
    ray: Ray,
) -> (Option<(f32, usize)>, u64, u64) {
    let mut r = ray;
    let mut state = bvh.new_traversal(ray.direction);
    let mut node;
    let (mut nodes, mut tests) = (1u64, 0u64);
    let mut best = None;
    obvhs::traverse!(
        bvh,
        node,
        state,
        {
            nodes += 1;
            node.intersect_ray(&r, state.oct_inv4)
        },
        {
            tests += 1;
            let prim = bvh.primitive_indices[state.primitive_id as usize] as usize;
            let t = tris[prim].intersect(&r);
            if t < r.tmax {
                r.tmax = t;
                best = Some((t, prim));
            }
        }
    );
    (best, nodes, tests)
}
