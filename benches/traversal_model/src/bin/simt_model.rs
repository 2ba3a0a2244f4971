//! A lockstep model of the BLAS walk (Ylitie et al.'s loop, as `src/shaders/bvh.wgsl` has it) over
//! 32-lane warps, each an 8×4 pixel tile of an 8×8 workgroup as `ray_bench.wgsl` dispatches
//! tray_racing's workload: a warp pays one step for a node test if any of its lanes tests a
//! node, and one step per iteration of the triangle loop while any lane is in it. It compares
//! the crate's loop with triangle postponing at three thresholds, with one triangle test per
//! loop iteration (`tri1`, which the H100 measured, docs/notes/optimisation.md), and with each lane
//! starting its bounce ray as soon as its camera ray ends (`chain`):
//!
//! ```text
//! simt_model ../../../shared/scenes/tray-cornell/cornell_box.obj x [STRIDE [PRESET]]
//! simt_model terrain 2048 [STRIDE [PRESET]]
//! ```
//!
//! STRIDE (default 1) models every STRIDE-th warp tile in each direction. PRESET is the BLAS's
//! obvhs build preset: `medium` (the default), `slow`, `very_slow`, `slow_nosplit` (what the
//! crate builds up to a million triangles, `scene::bvh::blas_build_params`), or `medium` with
//! one of `slow`'s settings: `xp_ploc` (search distance), `xp_sd2` (search depth threshold),
//! `xp_r20` (reinsertion ratio), `xp_u128` (sort precision). `EXTRA=x,y,z` adds a small
//! triangle there, which moves the scene's bounds (`Workload::from_args`). Costs are in triangle
//! tests, a node test counted as three; the last column adds one per loop iteration.
use glam::{UVec2, Vec3A};
use obvhs::{
    BvhBuildParams, cwbvh::CwBvh, cwbvh::builder::build_cwbvh_from_tris, ray::Ray,
    triangle::Triangle,
};
use std::time::Duration;
use traversal_model::{HEIGHT, WIDTH, Workload};

struct Lane {
    ray: Ray,
    oct: u32,
    node_group: UVec2,
    stack: Vec<UVec2>,
    tri: UVec2,
    done: bool,
    best: Option<(f32, usize)>,
    /// The ray this lane traces next, without waiting for the warp (`chain`).
    next: Option<Ray>,
}

impl Lane {
    fn new(ray: Option<Ray>) -> Self {
        let (ray, done) = match ray {
            Some(r) => (r, false),
            None => (Ray::new_inf(Vec3A::ZERO, Vec3A::X), true),
        };
        let d = ray.direction;
        let oct = (if d.x < 0.0 { 0 } else { 0x04040404 })
            | (if d.y < 0.0 { 0 } else { 0x02020202 })
            | (if d.z < 0.0 { 0 } else { 0x01010101 });
        Lane {
            ray,
            oct,
            node_group: UVec2::new(0, 0x80000000),
            stack: Vec::new(),
            tri: UVec2::ZERO,
            done,
            best: None,
            next: None,
        }
    }

    /// The next node of the current group: as `traverse_blas` in `bvh.wgsl`.
    fn test_node(&mut self, bvh: &CwBvh) {
        let group = self.node_group.y;
        let bit = 31 - (group & 0xff000000).leading_zeros();
        self.node_group.y = group & !(1 << bit);
        if self.node_group.y & 0xff000000 != 0 {
            self.stack.push(self.node_group);
        }
        let slot = (bit - 24) ^ (self.oct & 0xff);
        let index = self.node_group.x + (group & !(0xffffffffu32 << slot)).count_ones();
        let n = &bvh.nodes[index as usize];
        let hits = n.intersect_ray(&self.ray, self.oct);
        self.node_group = UVec2::new(n.child_base_idx, (hits & 0xff000000) | n.imask as u32);
        self.tri = UVec2::new(n.primitive_base_idx, hits & 0x00ffffff);
    }

    /// The next triangle of the current triangle group.
    fn test_triangle(&mut self, bvh: &CwBvh, tris: &[Triangle]) {
        let bit = 31 - self.tri.y.leading_zeros();
        self.tri.y &= !(1 << bit);
        let prim = bvh.primitive_indices[(self.tri.x + bit) as usize] as usize;
        let t = tris[prim].intersect(&self.ray);
        if t < self.ray.tmax {
            self.ray.tmax = t;
            self.best = Some((t, prim));
        }
    }

    /// Pops the next group once the current one has no nodes left; a lane with nothing left
    /// starts its next ray, if it has one, or is done.
    fn pop_when_empty(&mut self) {
        if self.node_group.y & 0xff000000 != 0 {
            return;
        }
        match self.stack.pop() {
            Some(g) => self.node_group = g,
            None => match self.next.take() {
                Some(r) => *self = Lane::new(Some(r)),
                None => self.done = true,
            },
        }
    }
}

/// Warp steps, and the lanes' tests behind them.
#[derive(Default, Clone, Copy)]
struct Cost {
    node_steps: u64,
    tri_steps: u64,
    lane_nodes: u64,
    lane_tris: u64,
    iterations: u64,
}

impl std::ops::Add for Cost {
    type Output = Cost;
    fn add(self, o: Cost) -> Cost {
        Cost {
            node_steps: self.node_steps + o.node_steps,
            tri_steps: self.tri_steps + o.tri_steps,
            lane_nodes: self.lane_nodes + o.lane_nodes,
            lane_tris: self.lane_tris + o.lane_tris,
            iterations: self.iterations + o.iterations,
        }
    }
}

impl Cost {
    /// In triangle tests, a node step weighing `node` and each loop iteration `iteration`.
    fn weighed(&self, node: f64, iteration: f64) -> f64 {
        self.node_steps as f64 * node + self.tri_steps as f64 + self.iterations as f64 * iteration
    }
}

/// The loop a warp runs.
#[derive(Clone, Copy, PartialEq)]
enum Walk {
    /// The crate's: a node, then all of its triangles.
    Crate,
    /// The crate's, with a lane's triangle group set aside while fewer than 1/n of the lanes
    /// that began the iteration are testing triangles and it has nodes left.
    Postpone(u32),
    /// One test per iteration: a triangle if the lane has one pending, else a node (`tri1`).
    OneTest,
}

fn simulate(bvh: &CwBvh, tris: &[Triangle], lanes: &mut [Lane], walk: Walk) -> Cost {
    let mut c = Cost::default();
    loop {
        let active: Vec<usize> = (0..lanes.len()).filter(|&i| !lanes[i].done).collect();
        if active.is_empty() {
            break;
        }
        let n_active = active.len() as u32;
        c.iterations += 1;
        if walk == Walk::OneTest {
            let (mut any_node, mut any_tri) = (false, false);
            for &i in &active {
                let l = &mut lanes[i];
                if l.tri.y != 0 {
                    any_tri = true;
                    c.lane_tris += 1;
                    l.test_triangle(bvh, tris);
                } else if l.node_group.y & 0xff000000 != 0 {
                    any_node = true;
                    c.lane_nodes += 1;
                    l.test_node(bvh);
                }
                if l.tri.y == 0 {
                    l.pop_when_empty();
                }
            }
            c.node_steps += any_node as u64;
            c.tri_steps += any_tri as u64;
            continue;
        }
        // Node phase.
        let mut any_node = false;
        for &i in &active {
            let l = &mut lanes[i];
            l.tri = UVec2::ZERO;
            if l.node_group.y & 0xff000000 != 0 {
                any_node = true;
                c.lane_nodes += 1;
                l.test_node(bvh);
            } else if matches!(walk, Walk::Postpone(_)) {
                // A postponed triangle group, popped.
                l.tri = l.node_group;
                l.node_group = UVec2::ZERO;
            }
        }
        if any_node {
            c.node_steps += 1;
        }
        // Triangle loop: one warp step per iteration while any lane is in it.
        let mut in_loop: Vec<usize> = active
            .iter()
            .copied()
            .filter(|&i| lanes[i].tri.y != 0)
            .collect();
        while !in_loop.is_empty() {
            if let Walk::Postpone(div) = walk {
                if (in_loop.len() as u32) * div < n_active {
                    in_loop.retain(|&i| {
                        let l = &mut lanes[i];
                        if l.node_group.y & 0xff000000 != 0 {
                            l.stack.push(l.tri);
                            l.tri = UVec2::ZERO;
                            false
                        } else {
                            true
                        }
                    });
                    if in_loop.is_empty() {
                        break;
                    }
                }
            }
            c.tri_steps += 1;
            for &i in &in_loop {
                c.lane_tris += 1;
                lanes[i].test_triangle(bvh, tris);
            }
            in_loop.retain(|&i| lanes[i].tri.y != 0);
        }
        for &i in &active {
            lanes[i].pop_when_empty();
        }
    }
    c
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let work = Workload::from_args(&args);
    let tris = &work.tris;
    let bvh = build_cwbvh_from_tris(
        tris,
        match args.get(4).map(String::as_str) {
            None | Some("medium") => BvhBuildParams::medium_build(),
            Some("slow") => BvhBuildParams::slow_build(),
            Some("very_slow") => BvhBuildParams::very_slow_build(),
            Some("slow_nosplit") => BvhBuildParams {
                pre_split: false,
                ..BvhBuildParams::slow_build()
            },
            Some("xp_ploc") => BvhBuildParams {
                ploc_search_distance: obvhs::ploc::PlocSearchDistance::High,
                ..BvhBuildParams::medium_build()
            },
            Some("xp_sd2") => BvhBuildParams {
                search_depth_threshold: 2,
                ..BvhBuildParams::medium_build()
            },
            Some("xp_r20") => BvhBuildParams {
                reinsertion_batch_ratio: 0.2,
                ..BvhBuildParams::medium_build()
            },
            Some("xp_u128") => BvhBuildParams {
                sort_precision: obvhs::ploc::SortPrecision::U128,
                ..BvhBuildParams::medium_build()
            },
            Some(other) => panic!("unknown preset {other}: medium, slow or very_slow"),
        },
        &mut Duration::default(),
    );
    // Every `stride`-th warp tile in each direction, to keep the model quick.
    let stride: usize = args.get(3).map(|s| s.parse().unwrap()).unwrap_or(1);
    let variants = [
        ("off", Walk::Crate),
        ("1/5", Walk::Postpone(5)),
        ("1/3", Walk::Postpone(3)),
        ("1/2", Walk::Postpone(2)),
        ("tri1", Walk::OneTest),
    ];
    // Per variant, camera and bounce rays.
    let mut totals = vec![[Cost::default(); 2]; variants.len()];
    // `chain`: each lane starts its bounce ray as soon as its camera ray ends, instead of when
    // the warp's last camera ray does (one walk for both, so only in the `both` rows).
    let mut chain = Cost::default();
    for ty in (0..HEIGHT / 4).step_by(stride) {
        for tx in (0..WIDTH / 8).step_by(stride) {
            let pixels: Vec<(usize, usize)> =
                (0..32).map(|k| (tx * 8 + k % 8, ty * 4 + k / 8)).collect();
            let primary: Vec<Ray> = pixels.iter().map(|&(x, y)| work.camera_ray(x, y)).collect();
            for (vi, &(_, walk)) in variants.iter().enumerate() {
                let mut lanes: Vec<Lane> = primary.iter().map(|r| Lane::new(Some(*r))).collect();
                let c = simulate(&bvh, tris, &mut lanes, walk);
                totals[vi][0] = totals[vi][0] + c;
                let bounce: Vec<Option<Ray>> = lanes
                    .iter()
                    .zip(&pixels)
                    .map(|(l, &(x, y))| {
                        l.best
                            .map(|(t, prim)| work.bounce_ray(&l.ray, t, prim, x, y))
                    })
                    .collect();
                if walk == Walk::Crate {
                    let mut chained: Vec<Lane> = primary
                        .iter()
                        .zip(&bounce)
                        .map(|(r, b)| Lane {
                            next: *b,
                            ..Lane::new(Some(*r))
                        })
                        .collect();
                    chain = chain + simulate(&bvh, tris, &mut chained, Walk::Crate);
                }
                let mut lanes: Vec<Lane> = bounce.into_iter().map(Lane::new).collect();
                let c = simulate(&bvh, tris, &mut lanes, walk);
                totals[vi][1] = totals[vi][1] + c;
            }
        }
    }
    println!(
        "| variant | rays | loop iterations | warp node steps | warp triangle steps | lane node tests | lane triangle tests | node-step use | triangle-step use | cost (node = 3 triangles) | with 1 a loop iteration |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for (ri, rays) in ["camera", "bounce", "both"].into_iter().enumerate() {
        let part = |t: &[Cost; 2]| if ri < 2 { t[ri] } else { t[0] + t[1] };
        let base = part(&totals[0]);
        let mut rows: Vec<(&str, Cost)> = variants
            .iter()
            .zip(&totals)
            .map(|(v, t)| (v.0, part(t)))
            .collect();
        if ri == 2 {
            rows.push(("chain", chain));
        }
        for (v, c) in rows {
            let rel = |node: f64, iteration: f64| {
                c.weighed(node, iteration) / base.weighed(node, iteration)
            };
            println!(
                "| {v} | {rays} | {} | {} | {} | {} | {} | {:.3} | {:.3} | {:.4} | {:.4} |",
                c.iterations,
                c.node_steps,
                c.tri_steps,
                c.lane_nodes,
                c.lane_tris,
                c.lane_nodes as f64 / (32.0 * c.node_steps as f64),
                c.lane_tris as f64 / (32.0 * c.tri_steps as f64),
                rel(3.0, 0.0),
                rel(3.0, 1.0)
            );
        }
    }
}
