//! The table behind the specular lobe's multiple-scattering compensation: the directional albedo
//! E(μ, α) of single-scattering GGX with F = 1, integrated here at startup with the same model
//! the shader evaluates (GGX D, height-correlated Smith G2).
//!
//! E(μ, α) = ∫ D(h) G2(wo, wi) / (4 μo μi) · μi dωi. Sampling visible normals turns the integral
//! into the mean of G2 / G1(wo) over the visible-normal distribution (Heitz 2018), a smooth
//! integrand that a stratified midpoint rule over the sampler's unit square resolves to ~10⁻⁴
//! with 64 × 64 points, at any roughness.

use crate::gpu_types::{GpuSpecularAlbedo, SPECULAR_ALBEDO_SIZE};
use bevy::math::DVec3;
use bevy::render::{
    render_resource::{
        Extent3d, TextureDataOrder, TextureDescriptor, TextureDimension, TextureFormat,
        TextureUsages, TextureView, TextureViewDescriptor,
    },
    renderer::{RenderDevice, RenderQueue},
};
use std::f64::consts::PI;
use std::sync::OnceLock;

/// Strata per axis of the sampler's unit square.
const STRATA: usize = 64;

fn ggx_t(alpha: f64, w: DVec3) -> f64 {
    (alpha * alpha * (w.x * w.x + w.y * w.y) + w.z * w.z).sqrt()
}

/// The visible normal for `u` by the spherical-cap method (Dupuy & Benyoub, HPG 2023), as
/// `ggx_sample_visible_normal` in `bsdf.wgsl` with k = 1.
fn sample_visible_normal(alpha: f64, wo: DVec3, u: [f64; 2]) -> DVec3 {
    let i = DVec3::new(wo.x * alpha, wo.y * alpha, wo.z).normalize();
    let phi = 2.0 * PI * u[0];
    let z = (1.0 - u[1]) * (1.0 + i.z) - i.z;
    let sin_theta = (1.0 - z * z).max(0.0).sqrt();
    let m = i + DVec3::new(sin_theta * phi.cos(), sin_theta * phi.sin(), z);
    DVec3::new(m.x * alpha, m.y * alpha, m.z)
        .try_normalize()
        .unwrap_or(DVec3::Z)
}

/// E(μ, α): the fraction of light single-scattering GGX with F = 1 reflects at incidence
/// cosine `mu`.
pub fn directional_albedo(mu: f64, alpha: f64) -> f64 {
    let mu = mu.clamp(1e-6, 1.0);
    let wo = DVec3::new((1.0 - mu * mu).max(0.0).sqrt(), 0.0, mu);
    let g1_o = 2.0 * mu / (mu + ggx_t(alpha, wo));
    let mut sum = 0.0;
    for a in 0..STRATA {
        for b in 0..STRATA {
            let u = [
                (a as f64 + 0.5) / STRATA as f64,
                (b as f64 + 0.5) / STRATA as f64,
            ];
            let h = sample_visible_normal(alpha, wo, u);
            let wi = 2.0 * wo.dot(h) * h - wo;
            if wi.z <= 0.0 {
                continue;
            }
            let g2 = 2.0 * mu * wi.z / (wi.z * ggx_t(alpha, wo) + mu * ggx_t(alpha, wi));
            sum += g2 / g1_o;
        }
    }
    sum / (STRATA * STRATA) as f64
}

/// The table on a closed grid, so that μ = 1 and roughness 1 are nodes, not extrapolations:
/// entry (μ index i, roughness index j) is E(i/(N−1), r²) with r = j/(N−1), row-major by
/// roughness, as `ggx_directional_albedo` reads it. The μ = 0 column holds E at μ = 10⁻³, where
/// the lobe is still defined.
pub(crate) fn specular_albedo_table() -> &'static GpuSpecularAlbedo {
    static TABLE: OnceLock<GpuSpecularAlbedo> = OnceLock::new();
    TABLE.get_or_init(|| {
        let n = SPECULAR_ALBEDO_SIZE;
        let mut table = GpuSpecularAlbedo {
            values: [0.0; SPECULAR_ALBEDO_SIZE * SPECULAR_ALBEDO_SIZE],
        };
        for j in 0..n {
            let r = j as f64 / (n - 1) as f64;
            for i in 0..n {
                let mu = (i as f64 / (n - 1) as f64).max(1e-3);
                table.values[j * n + i] = directional_albedo(mu, r * r) as f32;
            }
        }
        table
    })
}

/// The table as the texture the shader reads (binding 9 of the scene bind group).
pub(crate) fn specular_albedo_texture(device: &RenderDevice, queue: &RenderQueue) -> TextureView {
    let size = SPECULAR_ALBEDO_SIZE as u32;
    let texture = device.create_texture_with_data(
        queue,
        &TextureDescriptor {
            label: Some("path_tracer_specular_albedo"),
            size: Extent3d {
                width: size,
                height: size,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: TextureDimension::D2,
            format: TextureFormat::R32Float,
            usage: TextureUsages::TEXTURE_BINDING,
            view_formats: &[],
        },
        TextureDataOrder::LayerMajor,
        bytemuck::bytes_of(specular_albedo_table()),
    );
    texture.create_view(&TextureViewDescriptor::default())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute-force quadrature over the hemisphere of wi, without importance sampling: an
    /// independent check of the visible-normal integral.
    fn brute_force(mu: f64, alpha: f64) -> f64 {
        let n = 600;
        let wo = DVec3::new((1.0 - mu * mu).sqrt(), 0.0, mu);
        let mut sum = 0.0;
        for i in 0..n {
            let ct = (i as f64 + 0.5) / n as f64;
            let st = (1.0 - ct * ct).sqrt();
            for j in 0..n {
                let phi = 2.0 * PI * (j as f64 + 0.5) / n as f64;
                let wi = DVec3::new(st * phi.cos(), st * phi.sin(), ct);
                let h = (wo + wi).normalize();
                let a2 = alpha * alpha;
                let s = h.x * h.x + h.y * h.y + a2 * h.z * h.z;
                let d = a2 / (PI * s * s);
                let g2 = 2.0 * mu * ct / (ct * ggx_t(alpha, wo) + mu * ggx_t(alpha, wi));
                sum += d * g2 / (4.0 * mu);
            }
        }
        sum * 2.0 * PI / (n * n) as f64
    }

    #[test]
    fn albedo_at_normal_incidence_and_alpha_one_is_one_minus_ln_two() {
        // With α = 1 and μo = 1: D = 1/π and G2 = 2μi / (1 + μi), so
        // E = (1/2π) ∫ μi / (1 + μi) dω = ∫₀¹ μ / (1 + μ) dμ = 1 − ln 2.
        let e = directional_albedo(1.0, 1.0);
        assert!((e - (1.0 - 2f64.ln())).abs() < 1e-4, "E(1, 1) = {e}");
    }

    #[test]
    fn visible_normal_integral_matches_brute_force() {
        for (mu, alpha) in [(0.9, 0.5), (0.5, 0.8), (0.3, 0.3), (0.1, 1.0)] {
            let a = directional_albedo(mu, alpha);
            let b = brute_force(mu, alpha);
            assert!((a - b).abs() < 2e-3, "E({mu}, {alpha}): {a} vs {b}");
        }
    }

    #[test]
    fn table_is_bounded_and_smooth_lobes_lose_nothing() {
        let t = specular_albedo_table();
        let n = SPECULAR_ALBEDO_SIZE;
        for j in 0..n {
            for i in 0..n {
                let e = t.values[j * n + i];
                assert!(e > 0.0 && e <= 1.0 + 1e-5, "E[{i}, {j}] = {e}");
            }
        }
        // The smoothest row keeps essentially all energy; roughness loses it monotonically.
        assert!(t.values[n - 1] > 0.999);
        for j in 1..n {
            assert!(t.values[j * n + n - 1] <= t.values[(j - 1) * n + n - 1] + 1e-5);
        }
    }
}
