//! The light list over emissive triangles: every one chosen in proportion to its emitted power
//! through an alias table, so next-event estimation picks a light in O(1) whatever their number.

use crate::gpu_types::{
    GpuInstance, GpuLightTriangle, GpuMaterial, GpuTriangle, INSTANCE_MATERIAL_MASK, MATERIAL_UNLIT,
};
use crate::maths::luminance;
use bevy::prelude::*;

/// Emissive triangles of the placed instances and their total selection weight.
///
/// A triangle's weight is luminance(Le) · area: its emitted power up to the constant π, which the
/// normalisation removes. Zero-area and black triangles are left out, since they emit nothing.
/// `instances` gives each GPU instance that shading sees (not a merged BLAS, whose sources are
/// instances of their own) with its index in the instance buffer and its mesh's leaf-order
/// triangles.
pub(crate) fn emissive_triangles<'a>(
    instances: impl IntoIterator<Item = (u32, &'a GpuInstance, &'a [GpuTriangle])>,
    materials: &[GpuMaterial],
) -> (Vec<(u32, u32)>, Vec<f64>) {
    let mut lights = Vec::new();
    let mut weights = Vec::new();
    for (index, instance, triangles) in instances {
        let material = &materials[(instance.material & INSTANCE_MATERIAL_MASK) as usize];
        let y = luminance(Vec3::from(material.emissive));
        // Unlit surfaces show their base colour instead of emitting (`path_trace.wgsl`).
        if y.is_nan() || y <= 0.0 || material.flags & MATERIAL_UNLIT != 0 {
            continue;
        }
        let m = instance.world_from_object;
        let to_world = |p: [f32; 3]| {
            let p = Vec4::new(p[0], p[1], p[2], 1.0);
            Vec3::new(
                Vec4::from(m[0]).dot(p),
                Vec4::from(m[1]).dot(p),
                Vec4::from(m[2]).dot(p),
            )
        };
        for (local, t) in triangles.iter().enumerate() {
            let (a, b, c) = (to_world(t.a), to_world(t.b), to_world(t.c));
            let area = 0.5 * (b - a).cross(c - a).length() as f64;
            if area > 0.0 && area.is_finite() {
                lights.push((index, local as u32));
                weights.push(y as f64 * area);
            }
        }
    }
    (lights, weights)
}

/// Vose's alias method ("A Linear Algorithm for Generating Random Numbers with a Given
/// Distribution", IEEE TSE 1991): slot i keeps itself with probability `probability`, else
/// yields `alias`, and each entry ends up chosen with probability weight / total.
pub(crate) fn alias_table(entries: &[(u32, u32)], weights: &[f64]) -> Vec<GpuLightTriangle> {
    let n = weights.len();
    let total: f64 = weights.iter().sum();
    if n == 0 || total.is_nan() || total <= 0.0 {
        return Vec::new();
    }
    let mut scaled: Vec<f64> = weights.iter().map(|w| w * n as f64 / total).collect();
    let mut table: Vec<GpuLightTriangle> = entries
        .iter()
        .enumerate()
        .map(|(i, &(instance, triangle))| GpuLightTriangle {
            instance,
            triangle,
            probability: 1.0,
            alias_slot: i as u32,
        })
        .collect();
    let (mut small, mut large): (Vec<usize>, Vec<usize>) = (0..n).partition(|&i| scaled[i] < 1.0);
    while let (Some(s), Some(&l)) = (small.pop(), large.last()) {
        table[s].probability = scaled[s] as f32;
        table[s].alias_slot = l as u32;
        scaled[l] -= 1.0 - scaled[s];
        if scaled[l] < 1.0 {
            large.pop();
            small.push(l);
        }
    }
    // What remains is 1 up to rounding: those slots keep themselves.
    table
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The probability of each entry implied by the table, as the shader samples it.
    fn implied(table: &[GpuLightTriangle]) -> Vec<f64> {
        let n = table.len() as f64;
        let mut p = vec![0.0; table.len()];
        for (i, e) in table.iter().enumerate() {
            p[i] += e.probability as f64 / n;
            p[e.alias_slot as usize] += (1.0 - e.probability as f64) / n;
        }
        p
    }

    #[test]
    fn alias_table_reproduces_the_weights() {
        let weights = [5.0, 1.0, 0.0, 3.0, 0.25, 10.0, 1e-6];
        let entries: Vec<_> = (0..weights.len() as u32).map(|i| (i, 0)).collect();
        let table = alias_table(&entries, &weights);
        let total: f64 = weights.iter().sum();
        for (p, w) in implied(&table).iter().zip(weights) {
            assert!((p - w / total).abs() < 1e-6, "{p} vs {}", w / total);
        }
        assert!(alias_table(&[], &[]).is_empty());
        assert!(alias_table(&[(0, 0)], &[0.0]).is_empty());
    }

    #[test]
    fn black_and_degenerate_emitters_are_left_out() {
        let tri = |a: [f32; 3], b: [f32; 3], c: [f32; 3]| GpuTriangle {
            a,
            b,
            c,
            ..default()
        };
        let identity = [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ];
        let scaled = [
            [2.0, 0.0, 0.0, 0.0],
            [0.0, 2.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ];
        let triangles = [
            tri([0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
            tri([0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]),
        ];
        let materials = [
            GpuMaterial {
                emissive: [1.0, 1.0, 1.0],
                ..default()
            },
            GpuMaterial::default(),
        ];
        let instance = |m, material| GpuInstance {
            world_from_object: m,
            material,
            ..default()
        };
        let instances = [
            instance(identity, 0),
            instance(scaled, 0),
            instance(identity, 1),
        ];
        let (lights, weights) = emissive_triangles(
            instances
                .iter()
                .enumerate()
                .map(|(n, i)| (n as u32, i, &triangles[..])),
            &materials,
        );
        // The collinear triangle and the black instance emit nothing.
        assert_eq!(lights, vec![(0, 0), (1, 0)]);
        assert_eq!(weights.len(), 2);
        // The scaled instance has four times the area.
        assert!((weights[1] / weights[0] - 4.0).abs() < 1e-6);
    }
}
