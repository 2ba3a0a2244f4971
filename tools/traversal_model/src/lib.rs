//! What the two models share: tray_racing's OBJ as obvhs triangles, and the hash that seeds
//! each pixel's bounce direction.
use glam::vec3a;
use obvhs::triangle::Triangle;

/// The triangles of an OBJ file, every object in one list, as tray_racing flattens them.
pub fn load(path: &str) -> Vec<Triangle> {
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
pub fn hash(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846ca68b);
    x ^ (x >> 16)
}
