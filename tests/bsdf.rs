//! The BSDF lobes of `bsdf.wgsl`, run on the GPU through the probe entry point and checked by
//! statistics: χ² goodness of fit of every sampler against its own pdf (pbrt-v4's
//! `bsdfs_test.cpp` method: 80 × 160 (θ, φ) bins, expected counts from the pdf integrated over
//! each bin, cells with expected counts under 5 pooled, significance 1 % with a Šidák
//! correction over all cases), the pdf's integral against the fraction of samples kept,
//! eval/pdf agreement, reciprocity, furnace and energy bounds, and finite output on hard cases.

use crate::common::{GPU, Rng};
use bevy::prelude::*;
use bevy_path_tracer::diagnostics::gpu_types::*;
use bevy_path_tracer::diagnostics::{PathTracerDiagnosticsPlugin, probe_bsdf};
use bevy_path_tracer::offline::headless_app_with;
use bevy_path_tracer::testing::directional_albedo;
use std::f64::consts::PI;

const THETA_BINS: usize = 80;
const PHI_BINS: usize = 160;
/// 4-point Gauss–Legendre on [−1, 1].
const GAUSS_NODES: [f64; 4] = [
    -0.861_136_311_594_052_6,
    -0.339_981_043_584_856_3,
    0.339_981_043_584_856_3,
    0.861_136_311_594_052_6,
];
const GAUSS_WEIGHTS: [f64; 4] = [
    0.347_854_845_137_453_8,
    0.652_145_154_862_546_1,
    0.652_145_154_862_546_1,
    0.347_854_845_137_453_8,
];
const SAMPLES: usize = 1 << 19;
const SIGNIFICANCE: f64 = 0.01;
/// Every χ² case in this file, for the Šidák correction.
const CASES: usize = 39;

/// A StandardMaterial resolved the way `resolve_surface` resolves it, for the probe.
#[allow(clippy::too_many_arguments)]
fn standard(
    base: f32,
    metallic: f32,
    roughness: f32,
    reflectance: f32,
    specular_transmission: f32,
    diffuse_transmission: f32,
    eta: f32,
    thin: bool,
) -> GpuShadingMaterial {
    let f0d = 0.16 * reflectance * reflectance;
    let f0 = f0d + (base - f0d) * metallic;
    let diffuse = base * (1.0 - metallic) * (1.0 - specular_transmission);
    GpuShadingMaterial {
        base_color: [base; 3],
        alpha: roughness * roughness,
        diffuse: [diffuse * (1.0 - diffuse_transmission); 3],
        perceptual_roughness: roughness,
        normal_reflectance: [f0; 3],
        transmission: specular_transmission * (1.0 - metallic),
        diffuse_transmission: [diffuse * diffuse_transmission; 3],
        eta,
        thin: thin as u32,
        _pad: [0; 3],
    }
}

fn lobe_material(alpha: f32, f0: f32, eta: f32) -> GpuShadingMaterial {
    GpuShadingMaterial {
        base_color: [1.0; 3],
        alpha,
        diffuse: [1.0; 3],
        perceptual_roughness: alpha.sqrt(),
        normal_reflectance: [f0; 3],
        eta,
        ..default()
    }
}

fn direction(theta_degrees: f64) -> Vec3 {
    let t = theta_degrees.to_radians();
    Vec3::new(t.sin() as f32, 0.0, t.cos() as f32)
}

fn query(
    material: GpuShadingMaterial,
    lobe: u32,
    wo: Vec3,
    wi: Vec3,
    u: [f32; 3],
) -> GpuProbeQuery {
    GpuProbeQuery {
        material,
        wo: wo.to_array(),
        lobe,
        wi: wi.to_array(),
        u,
        ..default()
    }
}

fn spherical(theta: f64, phi: f64) -> Vec3 {
    Vec3::new(
        (theta.sin() * phi.cos()) as f32,
        (theta.sin() * phi.sin()) as f32,
        theta.cos() as f32,
    )
}

/// Draws `n` samples of the lobe at `wo`.
fn sample(
    app: &mut App,
    material: GpuShadingMaterial,
    lobe: u32,
    wo: Vec3,
    n: usize,
    seed: u64,
) -> Vec<GpuProbeResult> {
    let mut rng = Rng(seed);
    let queries: Vec<_> = (0..n)
        .map(|_| {
            query(
                material,
                lobe,
                wo,
                Vec3::Z,
                [rng.f32(), rng.f32(), rng.f32()],
            )
        })
        .collect();
    probe_bsdf(app, &queries).unwrap()
}

/// ln Γ(x) by Lanczos' approximation (g = 7, n = 9; Numerical Recipes 3rd ed. §6.1).
fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    let x = x - 1.0;
    let t = x + 7.5;
    let mut a = C[0];
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// The regularised upper incomplete gamma Q(a, x): a series below a + 1, Lentz's continued
/// fraction above (Numerical Recipes 3rd ed. §6.2).
fn gamma_q(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    let ln_prefactor = -x + a * x.ln() - ln_gamma(a);
    if x < a + 1.0 {
        let (mut term, mut sum, mut ap) = (1.0 / a, 1.0 / a, a);
        for _ in 0..10_000 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * 1e-15 {
                break;
            }
        }
        1.0 - sum * ln_prefactor.exp()
    } else {
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..10_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            d = if d.abs() < tiny { tiny } else { d };
            c = b + an / c;
            c = if c.abs() < tiny { tiny } else { c };
            d = 1.0 / d;
            let delta = d * c;
            h *= delta;
            if (delta - 1.0).abs() < 1e-15 {
                break;
            }
        }
        ln_prefactor.exp() * h
    }
}

struct Fit {
    p_value: f64,
    /// ∫ pdf over the sphere, by Gauss–Legendre quadrature in every bin.
    integral: f64,
    /// Fraction of samples that were valid (pdf > 0).
    kept: f64,
}

/// The χ² goodness of fit of the lobe's samples at `wo` to its pdf.
fn chi2(
    app: &mut App,
    name: &str,
    material: GpuShadingMaterial,
    lobe: u32,
    wo: Vec3,
    seed: u64,
) -> Fit {
    let samples = sample(app, material, lobe, wo, SAMPLES, seed);
    let mut observed = vec![0f64; THETA_BINS * PHI_BINS];
    let mut kept = 0usize;
    for s in &samples {
        // (A NaN pdf counts as invalid too.)
        if s.sampled_pdf.is_nan() || s.sampled_pdf <= 0.0 || s.sampled_flags & BSDF_FLAG_DELTA != 0
        {
            continue;
        }
        kept += 1;
        let w = Vec3::from(s.sampled_wi).as_dvec3().normalize();
        let theta = w.z.clamp(-1.0, 1.0).acos();
        let phi = w.y.atan2(w.x).rem_euclid(2.0 * PI);
        let i = ((theta / PI * THETA_BINS as f64) as usize).min(THETA_BINS - 1);
        let j = ((phi / (2.0 * PI) * PHI_BINS as f64) as usize).min(PHI_BINS - 1);
        observed[i * PHI_BINS + j] += 1.0;
    }

    // The pdf integrated over each bin by 4 × 4-point Gauss–Legendre: interior nodes only, so a
    // pdf that jumps at a bin edge (the horizon, at θ = 90°) is integrated from inside the bin.
    let (ht, hp) = (PI / THETA_BINS as f64, 2.0 * PI / PHI_BINS as f64);
    let gauss = || {
        GAUSS_NODES
            .iter()
            .zip(GAUSS_WEIGHTS)
            .map(|(x, w)| ((x + 1.0) / 2.0, w))
    };
    let mut queries = Vec::with_capacity(THETA_BINS * PHI_BINS * 16);
    let mut weights = Vec::with_capacity(queries.capacity());
    for i in 0..THETA_BINS {
        for j in 0..PHI_BINS {
            for (x, wx) in gauss() {
                for (y, wy) in gauss() {
                    let theta = (i as f64 + x) * ht;
                    let phi = (j as f64 + y) * hp;
                    queries.push(query(material, lobe, wo, spherical(theta, phi), [0.5; 3]));
                    weights.push(wx * wy / 4.0 * ht * hp * theta.sin());
                }
            }
        }
    }
    let pdfs = probe_bsdf(app, &queries).unwrap();
    let mut expected = vec![0f64; THETA_BINS * PHI_BINS];
    for (k, (r, w)) in pdfs.iter().zip(&weights).enumerate() {
        expected[k / 16] += r.eval_pdf as f64 * w * SAMPLES as f64;
    }
    // Where samples landed in a bin whose nodes all saw pdf 0, the density's support ends
    // inside the bin (grazing refraction): integrate those bins again on a 32 × 32 grid.
    let sparse: Vec<usize> = (0..expected.len())
        .filter(|&k| expected[k] == 0.0 && observed[k] > 0.0)
        .collect();
    if !sparse.is_empty() {
        let n = 32;
        let mut queries = Vec::new();
        for &k in &sparse {
            let (i, j) = (k / PHI_BINS, k % PHI_BINS);
            for a in 0..n {
                for b in 0..n {
                    let theta = (i as f64 + (a as f64 + 0.5) / n as f64) * ht;
                    let phi = (j as f64 + (b as f64 + 0.5) / n as f64) * hp;
                    queries.push(query(material, lobe, wo, spherical(theta, phi), [0.5; 3]));
                }
            }
        }
        let pdfs = probe_bsdf(app, &queries).unwrap();
        for (c, &k) in sparse.iter().enumerate() {
            let i = k / PHI_BINS;
            let mut sum = 0.0;
            for a in 0..n {
                let theta = (i as f64 + (a as f64 + 0.5) / n as f64) * ht;
                for b in 0..n {
                    sum += pdfs[c * n * n + a * n + b].eval_pdf as f64 * theta.sin();
                }
            }
            expected[k] = sum * ht * hp / (n * n) as f64 * SAMPLES as f64;
        }
    }
    let integral = expected.iter().sum::<f64>() / SAMPLES as f64;

    // Pool the sparse cells (pbrt-v4's chi2test).
    let mut order: Vec<usize> = (0..expected.len()).collect();
    order.sort_by(|&a, &b| expected[a].partial_cmp(&expected[b]).unwrap());
    let (mut statistic, mut dof) = (0.0, 0i64);
    let (mut pooled_observed, mut pooled_expected) = (0.0, 0.0);
    for &k in &order {
        let (o, e) = (observed[k], expected[k]);
        if e == 0.0 {
            assert!(
                o <= SAMPLES as f64 * 1e-5,
                "{name}: {o} samples where the pdf is 0 (θ bin {}, φ bin {})",
                k / PHI_BINS,
                k % PHI_BINS
            );
        } else if e < 5.0 || (pooled_expected > 0.0 && pooled_expected < 5.0) {
            pooled_observed += o;
            pooled_expected += e;
        } else {
            statistic += (o - e) * (o - e) / e;
            dof += 1;
        }
    }
    if pooled_expected > 0.0 {
        statistic += (pooled_observed - pooled_expected).powi(2) / pooled_expected;
        dof += 1;
    }
    dof -= 1;
    Fit {
        p_value: gamma_q(dof as f64 / 2.0, statistic / 2.0),
        integral,
        kept: kept as f64 / SAMPLES as f64,
    }
}

fn threshold() -> f64 {
    1.0 - (1.0 - SIGNIFICANCE).powf(1.0 / CASES as f64)
}

/// Asserts the fit is accepted and the pdf integrates to the fraction of samples kept, within
/// the binomial error of that fraction plus the quadrature's error on the sharpest lobes.
fn assert_fits(name: &str, fit: &Fit) {
    assert!(
        fit.p_value >= threshold(),
        "{name}: χ² rejects the sampler (p = {:.3e} < {:.3e})",
        fit.p_value,
        threshold()
    );
    let sigma = (fit.kept * (1.0 - fit.kept) / SAMPLES as f64).sqrt();
    assert!(
        (fit.integral - fit.kept).abs() <= 4.0 * sigma + 2e-3,
        "{name}: ∫pdf = {} but {} of the samples were kept",
        fit.integral,
        fit.kept
    );
}

fn probe_app() -> App {
    headless_app_with(PathTracerDiagnosticsPlugin)
}

#[test]
fn chi2_accepts_every_sampler_and_rejects_a_wrong_pdf() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let mut app = probe_app();
    let mut seed = 1;
    let mut run = |app: &mut App, name: String, m: GpuShadingMaterial, lobe: u32, wo: Vec3| {
        seed += 1;
        let fit = chi2(app, &name, m, lobe, wo, seed);
        assert_fits(&name, &fit);
    };
    for theta in [10.0, 50.0, 80.0] {
        let wo = direction(theta);
        run(
            &mut app,
            format!("cosine at {theta}°"),
            lobe_material(0.5, 1.0, 1.5),
            PROBE_LOBE_LAMBERT,
            wo,
        );
        for alpha in [0.05, 0.2, 0.5, 1.0] {
            run(
                &mut app,
                format!("GGX VNDF α {alpha} at {theta}°"),
                lobe_material(alpha, 1.0, 1.5),
                PROBE_LOBE_GGX,
                wo,
            );
        }
        for eta in [1.5, 1.0 / 1.5] {
            for alpha in [0.1, 0.4] {
                run(
                    &mut app,
                    format!("dielectric η {eta:.3} α {alpha} at {theta}°"),
                    lobe_material(alpha, 0.04, eta),
                    PROBE_LOBE_DIELECTRIC,
                    wo,
                );
            }
        }
        run(
            &mut app,
            format!("thin dielectric at {theta}°"),
            lobe_material(0.2, 0.04, 1.5),
            PROBE_LOBE_THIN_DIELECTRIC,
            wo,
        );
    }
    for (name, m) in [
        (
            "plastic",
            standard(0.8, 0.0, 0.4, 0.5, 0.0, 0.0, 1.5, false),
        ),
        (
            "brushed metal",
            standard(0.9, 1.0, 0.3, 0.5, 0.0, 0.0, 1.5, false),
        ),
        (
            "frosted glass over a diffuse core",
            standard(0.7, 0.0, 0.5, 0.5, 0.6, 0.0, 1.5, false),
        ),
        (
            "leaf (diffuse transmission)",
            standard(0.6, 0.2, 0.7, 0.5, 0.0, 0.5, 1.5, true),
        ),
    ] {
        for theta in [30.0, 75.0] {
            run(
                &mut app,
                format!("StandardMaterial {name} at {theta}°"),
                m,
                PROBE_LOBE_MATERIAL,
                direction(theta),
            );
        }
    }

    // The negative control: bounded VNDF samples judged against the unbounded density, a
    // plausible mistake the test must catch.
    let fit = chi2(
        &mut app,
        "negative control",
        lobe_material(0.5, 1.0, 1.5),
        PROBE_LOBE_WRONG_PDF,
        direction(80.0),
        99,
    );
    assert!(
        fit.p_value < threshold(),
        "the negative control passed (p = {})",
        fit.p_value
    );
}

#[test]
fn eval_pdf_and_sample_agree_and_the_core_brdf_is_reciprocal() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let mut app = probe_app();
    let cases = [
        (lobe_material(0.3, 0.9, 1.5), PROBE_LOBE_GGX),
        (lobe_material(0.3, 0.04, 1.5), PROBE_LOBE_DIELECTRIC),
        (lobe_material(0.3, 0.04, 1.0 / 1.5), PROBE_LOBE_DIELECTRIC),
        (lobe_material(0.3, 0.04, 1.5), PROBE_LOBE_THIN_DIELECTRIC),
        (
            standard(0.7, 0.3, 0.5, 0.5, 0.3, 0.2, 1.5, false),
            PROBE_LOBE_MATERIAL,
        ),
    ];
    for (m, lobe) in cases {
        for theta in [5.0, 45.0, 85.0] {
            for s in sample(&mut app, m, lobe, direction(theta), 4096, 7) {
                if s.sampled_pdf <= 0.0 || s.sampled_flags & BSDF_FLAG_DELTA != 0 {
                    continue;
                }
                let close = |a: f32, b: f32| (a - b).abs() <= 2e-3 * a.abs().max(b.abs()) + 1e-6;
                assert!(
                    close(s.sampled_pdf, s.resampled_pdf),
                    "lobe {lobe} pdf {} vs {}",
                    s.sampled_pdf,
                    s.resampled_pdf
                );
                for c in 0..3 {
                    assert!(
                        close(s.sampled_f[c], s.resampled_f[c]),
                        "lobe {lobe} f {:?} vs {:?}",
                        s.sampled_f,
                        s.resampled_f
                    );
                }
            }
        }
    }

    // GGX reflection without compensation and Lambert are reciprocal: f(wo, wi) = f(wi, wo).
    let mut rng = Rng(3);
    let mut forward = Vec::new();
    let mut backward = Vec::new();
    for _ in 0..2000 {
        let mut a = rng.unit_vector();
        let mut b = rng.unit_vector();
        a.z = a.z.abs();
        b.z = b.z.abs();
        let m = lobe_material(0.05 + rng.f32(), 0.5, 1.5);
        for lobe in [PROBE_LOBE_GGX, PROBE_LOBE_LAMBERT] {
            forward.push(query(m, lobe, a, b, [0.5; 3]));
            backward.push(query(m, lobe, b, a, [0.5; 3]));
        }
    }
    let f = probe_bsdf(&mut app, &forward).unwrap();
    let b = probe_bsdf(&mut app, &backward).unwrap();
    for (x, y) in f.iter().zip(&b) {
        let (x, y) = (x.eval_f[0], y.eval_f[0]);
        assert!(
            (x - y).abs() <= 1e-4 * x.abs().max(y.abs()) + 1e-7,
            "{x} vs {y}"
        );
    }
}

/// Mean of f·|cos|/pdf over `n` samples (delta samples included), and its standard error. This
/// is the fraction of energy scattered: refraction into a solid compresses radiance by 1/η²
/// while carrying the same flux, so refracted weights count η² times.
fn albedo(app: &mut App, m: GpuShadingMaterial, lobe: u32, wo: Vec3, n: usize) -> (f64, f64) {
    let samples = sample(app, m, lobe, wo, n, 11);
    let w: Vec<f64> = samples
        .iter()
        .map(|s| {
            if s.sampled_pdf > 0.0 {
                let refracted = s.sampled_wi[2] < 0.0 && m.thin == 0 && m.transmission > 0.0;
                let flux = if refracted { m.eta * m.eta } else { 1.0 };
                (Vec3::from(s.sampled_f).x * s.sampled_wi[2].abs() / s.sampled_pdf * flux) as f64
            } else {
                0.0
            }
        })
        .collect();
    let mean = w.iter().sum::<f64>() / n as f64;
    let var = w.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (mean, (var / n as f64).sqrt())
}

#[test]
fn white_metal_furnace_is_one_with_compensation_and_e_without() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let mut app = probe_app();
    for roughness in [0.1f32, 0.5, 1.0] {
        let metal = standard(1.0, 1.0, roughness, 0.5, 0.0, 0.0, 1.5, false);
        for mu in [1.0f64, 0.7, 0.3, 0.1] {
            let wo = Vec3::new((1.0 - mu * mu).sqrt() as f32, 0.0, mu as f32);
            let (with, sigma) = albedo(&mut app, metal, PROBE_LOBE_MATERIAL, wo, 1 << 16);
            assert!(
                (with - 1.0).abs() < 0.01 + 4.0 * sigma,
                "roughness {roughness}, μ {mu}: compensated albedo {with}"
            );
            let (without, sigma) = albedo(&mut app, metal, PROBE_LOBE_GGX, wo, 1 << 16);
            let e = directional_albedo(mu, (roughness * roughness) as f64);
            assert!(
                (without - e).abs() < 4.0 * sigma + 1e-3,
                "roughness {roughness}, μ {mu}: {without} vs E = {e}"
            );
        }
    }
    // E(1, 1) = 1 − ln 2 on the GPU's sampler too.
    let (e, sigma) = albedo(
        &mut app,
        standard(1.0, 1.0, 1.0, 0.5, 0.0, 0.0, 1.5, false),
        PROBE_LOBE_GGX,
        Vec3::Z,
        1 << 18,
    );
    assert!((e - (1.0 - 2f64.ln())).abs() < 4.0 * sigma, "E(1, 1) = {e}");
}

#[test]
fn energy_stays_within_the_additive_model() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let mut app = probe_app();
    // The largest excess over 1, for Bevy's default reflectance (0.5) and the maximum (1).
    let mut worst_excess = [0f64; 2];
    for roughness in [0.0f32, 0.1, 0.3, 0.6, 1.0] {
        for mu in [1.0f64, 0.5, 0.1, 0.02] {
            let wo = Vec3::new((1.0 - mu * mu).sqrt() as f32, 0.0, mu as f32);
            // Metals and glass conserve energy outright (up to the compensation table's
            // interpolation, 1 %).
            for m in [
                standard(1.0, 1.0, roughness, 0.5, 0.0, 0.0, 1.5, false),
                standard(1.0, 0.0, roughness, 0.5, 1.0, 0.0, 1.5, false),
                standard(1.0, 0.0, roughness, 0.5, 1.0, 0.0, 1.0 / 1.5, false),
                standard(1.0, 0.0, roughness, 0.5, 1.0, 0.0, 1.5, true),
            ] {
                let (a, sigma) = albedo(&mut app, m, PROBE_LOBE_MATERIAL, wo, 1 << 15);
                assert!(
                    a <= 1.01 + 4.0 * sigma,
                    "roughness {roughness}, μ {mu}: albedo {a} of {m:?}"
                );
            }
            // A white dielectric adds its specular lobe on top of a full diffuse albedo, as
            // Bevy's raster does: the excess over 1 is exactly the specular lobe's albedo.
            for reflectance in [0.5f32, 1.0] {
                let full = standard(1.0, 0.0, roughness, reflectance, 0.0, 0.0, 1.5, false);
                let (a, sigma) = albedo(&mut app, full, PROBE_LOBE_MATERIAL, wo, 1 << 15);
                let specular_only =
                    standard(0.0, 0.0, roughness, reflectance, 0.0, 0.0, 1.5, false);
                let (s, sigma_s) =
                    albedo(&mut app, specular_only, PROBE_LOBE_MATERIAL, wo, 1 << 15);
                assert!(s <= 1.0 + 4.0 * sigma_s, "specular albedo {s}");
                // (1e-5: f32 rounding where both are exact, at roughness 0.)
                assert!(
                    a <= 1.0 + s + 4.0 * (sigma + sigma_s) + 1e-5,
                    "roughness {roughness}, μ {mu}: {a} > 1 + {s}"
                );
                let w = &mut worst_excess[(reflectance == 1.0) as usize];
                *w = w.max(a - 1.0);
            }
        }
    }
    // docs/MATERIALS.md quotes these: the excess is the specular lobe's albedo, at most 1.
    println!(
        "largest albedo excess of a white dielectric: {:.3} (reflectance 0.5), {:.3} (reflectance 1)",
        worst_excess[0], worst_excess[1]
    );
    assert!(worst_excess.iter().all(|&w| w < 1.0), "{worst_excess:?}");
}

#[test]
fn hard_cases_stay_finite_and_bounded() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let mut app = probe_app();
    let materials = [
        standard(1.0, 1.0, 0.0, 0.5, 0.0, 0.0, 1.5, false),
        standard(1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.5, false),
        standard(0.0, 1.0, 0.5, 0.5, 0.0, 0.0, 1.5, false),
        standard(1.0, 0.0, 0.0, 0.5, 1.0, 0.0, 1.5, false),
        standard(1.0, 0.0, 0.0, 0.5, 1.0, 0.0, 1.0 / 1.5, false),
        standard(1.0, 0.0, 1.0, 0.5, 1.0, 0.0, 1.5, true),
        standard(1.0, 0.0, 0.0316, 0.5, 1.0, 0.0, 1.5, false),
        standard(1.0, 0.0, 0.032, 0.5, 0.5, 0.5, 1.0 / 1.5, false),
    ];
    let mut rng = Rng(5);
    let mut queries = Vec::new();
    for m in materials {
        for mu in [1.0f32, 0.5, 1e-2, 1e-4, 1e-7, 0.0] {
            let wo = Vec3::new((1.0 - mu * mu).sqrt(), 0.0, mu);
            for _ in 0..512 {
                let mut wi = rng.unit_vector();
                if rng.f32() < 0.1 {
                    wi = Vec3::new(-wo.x, -wo.y, wo.z);
                }
                queries.push(query(
                    m,
                    PROBE_LOBE_MATERIAL,
                    wo,
                    wi,
                    [rng.f32(), rng.f32(), rng.f32()],
                ));
            }
        }
    }
    for (q, r) in queries.iter().zip(probe_bsdf(&mut app, &queries).unwrap()) {
        let values = [
            Vec3::from(r.sampled_f),
            Vec3::from(r.resampled_f),
            Vec3::from(r.eval_f),
            Vec3::new(r.sampled_pdf, r.resampled_pdf, r.eval_pdf),
            Vec3::from(r.sampled_wi),
        ];
        assert!(values.iter().all(|v| v.is_finite()), "{q:?} → {r:?}");
        assert!(r.sampled_pdf >= 0.0 && r.eval_pdf >= 0.0);
        if r.sampled_pdf > 0.0 {
            // One bounce never more than doubles the light (the additive model's worst case),
            // besides the 1/η² of radiance refracted out of a denser medium.
            let weight = Vec3::from(r.sampled_f) * r.sampled_wi[2].abs() / r.sampled_pdf;
            let bound = 2.0 * (1.0 / (q.material.eta * q.material.eta)).max(1.0);
            assert!(weight.max_element() <= bound, "{q:?} → weight {weight}");
            assert!((Vec3::from(r.sampled_wi).length() - 1.0).abs() < 1e-3);
        }
    }
}
