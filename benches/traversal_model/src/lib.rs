//! What the two models share: tray_racing's workload on one of its two scenes, its camera rays
//! and a cosine-distributed bounce ray from each hit.
use glam::{Vec3A, vec3a};
use obvhs::{ray::Ray, triangle::Triangle};

/// 1920×1080, as tray_racing renders.
pub const WIDTH: usize = 1920;
pub const HEIGHT: usize = 1080;

/// A scene and its camera, from the command line: an OBJ file (tray-cornell, with tray_racing's
/// camera for it) or `terrain RES` (obvhs's `demoscene`, with tray_racing's camera for it).
pub struct Workload {
    pub tris: Vec<Triangle>,
    eye: Vec3A,
    forward: Vec3A,
    right: Vec3A,
    up: Vec3A,
}

impl Workload {
    pub fn from_args(args: &[String]) -> Self {
        let terrain = args[1] == "terrain";
        let (tris, eye, at, fov) = if terrain {
            let res = args[2].parse().expect("terrain RES");
            let tris = obvhs::test_util::geometry::demoscene(res, 0);
            (tris, vec3a(0.0, 0.0, 1.35), vec3a(0.0, 0.16, 0.35), 17f32)
        } else {
            (
                load(&args[1]),
                vec3a(0.0, 1.0, 2.1),
                vec3a(0.0, 1.0, 0.0),
                90f32,
            )
        };
        let mut tris = tris;
        // `EXTRA=x,y,z` adds a 1 mm triangle at that point. Placed outside the scene's bounds,
        // it moves them, and with them the Morton grid the builders sort by, so the same
        // geometry gets another tree of the same preset: how much a preset's trees vary.
        if let Ok(at) = std::env::var("EXTRA") {
            let v: Vec<f32> = at
                .split(',')
                .map(|x| x.parse().expect("EXTRA=x,y,z"))
                .collect();
            let p = vec3a(v[0], v[1], v[2]);
            tris.push(Triangle {
                v0: p,
                v1: p + vec3a(1e-3, 0.0, 0.0),
                v2: p + vec3a(0.0, 1e-3, 0.0),
            });
        }
        let forward = (at - eye).normalize();
        let tan = (fov.to_radians() * 0.5).tan();
        let right = forward.cross(Vec3A::Y).normalize() * tan * WIDTH as f32 / HEIGHT as f32;
        let up = right.cross(forward).normalize() * tan;
        Self {
            tris,
            eye,
            forward,
            right,
            up,
        }
    }

    /// The camera ray through the centre of pixel (x, y).
    pub fn camera_ray(&self, x: usize, y: usize) -> Ray {
        let u = (x as f32 + 0.5) / WIDTH as f32 * 2.0 - 1.0;
        let v = 1.0 - (y as f32 + 0.5) / HEIGHT as f32 * 2.0;
        Ray::new_inf(
            self.eye,
            (self.forward + self.right * u + self.up * v).normalize(),
        )
    }

    /// The bounce ray of pixel (x, y) from `ray`'s hit at distance `t` on triangle `prim`.
    pub fn bounce_ray(&self, ray: &Ray, t: f32, prim: usize, x: usize, y: usize) -> Ray {
        let d = ray.direction;
        let mut n = self.tris[prim].compute_normal();
        if n.dot(d) > 0.0 {
            n = -n;
        }
        let s = hash((y * WIDTH + x) as u32);
        let r1 = (s & 0xffff) as f32 / 65536.0;
        let r2 = (s >> 16) as f32 / 65536.0;
        let a = if n.z.abs() < 0.9 {
            n.cross(Vec3A::Z)
        } else {
            n.cross(Vec3A::X)
        }
        .normalize();
        let b = n.cross(a);
        let r = r1.sqrt();
        let phi = std::f32::consts::TAU * r2;
        let dir = (a * (r * phi.cos()) + b * (r * phi.sin()) + n * (1.0 - r1).sqrt()).normalize();
        Ray::new_inf(ray.origin + d * t + n * 1e-4, dir)
    }
}

/// The triangles of an OBJ file, every object in one list, as tray_racing flattens them.
fn load(path: &str) -> Vec<Triangle> {
    let o = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    let (models, _) = tobj::load_obj(path, &o).unwrap_or_else(|e| panic!("{path}: {e}"));
    let mut t = Vec::new();
    for m in models {
        let p = &m.mesh.positions;
        let v = |k: u32| {
            vec3a(
                p[3 * k as usize],
                p[3 * k as usize + 1],
                p[3 * k as usize + 2],
            )
        };
        for c in m.mesh.indices.chunks_exact(3) {
            t.push(Triangle {
                v0: v(c[0]),
                v1: v(c[1]),
                v2: v(c[2]),
            });
        }
    }
    t
}

/// An integer hash (Wellons's lowbias32), one per pixel for its bounce direction.
fn hash(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846ca68b);
    x ^ (x >> 16)
}
