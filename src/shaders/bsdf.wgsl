#define_import_path bevy_path_tracer::bsdf

#import bevy_render::maths::PI
#import bevy_path_tracer::maths::luminance
#import bevy_path_tracer::sampling::{INV_PI, sample_cosine_hemisphere, cosine_hemisphere_pdf}
#import bevy_path_tracer::scene_bindings::{specular_albedo, SPECULAR_ALBEDO_SIZE}
#import bevy_path_tracer::types::ShadingMaterial

// Every lobe follows one contract (pbrt-v4's BxDF): `*_eval(wo, wi)`, `*_sample(wo, u)` and
// `*_pdf(wo, wi)` in a local frame where +z is the shading normal on the side `wo` lies on
// (callers guarantee wo.z > 0), `wo` points to the viewer, and the random numbers come in as
// arguments so that tests can drive them. `f` excludes the cosine. Delta lobes set
// `BSDF_FLAG_DELTA`; their eval and pdf are 0, and their sample's `f / pdf` is the weight.
// docs/MATERIALS.md derives every formula here.

const BSDF_FLAG_REFLECTION: u32 = 1u;
const BSDF_FLAG_TRANSMISSION: u32 = 2u;
const BSDF_FLAG_DELTA: u32 = 4u;

/// GGX α below which a lobe is a perfect mirror or a perfectly smooth interface. At α = 10⁻³ the
/// lobe is 0.06° wide, under one pixel of a 1080p view with a 60° field of view, so nothing
/// visible is lost; below it D's peak 1/(πα²) and the sampling densities grow past 3·10⁵, where
/// f32 half vectors lose the precision to evaluate them and MIS weights turn to noise.
const DELTA_ALPHA: f32 = 1e-3;

struct BsdfSample {
    wi: vec3<f32>,
    f: vec3<f32>,
    pdf: f32,
    flags: u32,
}

fn invalid_sample() -> BsdfSample {
    return BsdfSample(vec3(0.0, 0.0, 1.0), vec3(0.0), 0.0, 0u);
}

fn same_hemisphere(wo: vec3<f32>, wi: vec3<f32>) -> bool {
    return wo.z * wi.z > 0.0;
}

// ---------------------------------------------------------------------------------------------
// Lambert

fn lambert_eval(albedo: vec3<f32>, wo: vec3<f32>, wi: vec3<f32>) -> vec3<f32> {
    if !same_hemisphere(wo, wi) {
        return vec3(0.0);
    }
    return albedo * INV_PI;
}

fn lambert_pdf(wo: vec3<f32>, wi: vec3<f32>) -> f32 {
    if !same_hemisphere(wo, wi) {
        return 0.0;
    }
    return cosine_hemisphere_pdf(abs(wi.z));
}

fn lambert_sample(albedo: vec3<f32>, wo: vec3<f32>, u: vec2<f32>) -> BsdfSample {
    var wi = sample_cosine_hemisphere(u);
    if wo.z < 0.0 {
        wi.z = -wi.z;
    }
    var s: BsdfSample;
    s.wi = wi;
    s.pdf = lambert_pdf(wo, wi);
    s.f = select(vec3(0.0), albedo * INV_PI, s.pdf > 0.0);
    s.flags = BSDF_FLAG_REFLECTION;
    return s;
}

// ---------------------------------------------------------------------------------------------
// Fresnel

/// (1 − c)⁵ by multiplications: `pow` is undefined for a negative base.
fn schlick_weight(c: f32) -> f32 {
    let t = saturate(1.0 - c);
    let t2 = t * t;
    return t2 * t2 * t;
}

/// Schlick's approximation (Schlick 1994) with Bevy's and Filament's f90 = saturate(50 · mean(F0))
/// (Bevy's `fresnel` in `pbr_lighting.wgsl`; Filament §4.8.3): 1 for every real material (F0 of
/// 2 % and up), falling to 0 below it, so that reflectance 0 removes the specular lobe at every
/// angle, as it does in raster, instead of leaving a grazing reflection the user switched off.
fn fresnel_schlick(f0: vec3<f32>, c: f32) -> vec3<f32> {
    let f90 = saturate(dot(f0, vec3(50.0 * 0.33)));
    return f0 + (f90 - f0) * schlick_weight(c);
}

/// Unpolarised Fresnel reflectance of a smooth dielectric interface, for incidence cosine
/// `cos_i` > 0 and relative index `eta` = n_transmitted / n_incident; 1 under total internal
/// reflection (pbrt-v4, FrDielectric).
fn fresnel_dielectric(cos_i: f32, eta: f32) -> f32 {
    let c = saturate(cos_i);
    let sin2_t = (1.0 - c * c) / (eta * eta);
    if sin2_t >= 1.0 {
        return 1.0;
    }
    let cos_t = sqrt(1.0 - sin2_t);
    let r_parallel = (eta * c - cos_t) / (eta * c + cos_t);
    let r_perpendicular = (c - eta * cos_t) / (c + eta * cos_t);
    return 0.5 * (r_parallel * r_parallel + r_perpendicular * r_perpendicular);
}

/// Reflectance of a thin slab with two such interfaces, summing every internal bounce:
/// R + T²R / (1 − R²) with T = 1 − R, which simplifies to 2R / (1 + R).
fn thin_slab_reflectance(r: f32) -> f32 {
    return 2.0 * r / (1.0 + r);
}

/// The direction refracted from `wo` through a microfacet of normal `h` (wo·h > 0), for
/// `eta` = n_t / n_i; w = 0 marks total internal reflection.
fn refract_direction(wo: vec3<f32>, h: vec3<f32>, eta: f32) -> vec4<f32> {
    let c = dot(wo, h);
    let sin2_t = (1.0 - c * c) / (eta * eta);
    if sin2_t >= 1.0 {
        return vec4(0.0);
    }
    let cos_t = sqrt(1.0 - sin2_t);
    return vec4(normalize(-wo / eta + (c / eta - cos_t) * h), 1.0);
}

fn mirror(wo: vec3<f32>) -> vec3<f32> {
    return vec3(-wo.x, -wo.y, wo.z);
}

// ---------------------------------------------------------------------------------------------
// GGX (Trowbridge–Reitz) with the height-correlated Smith masking of Heitz 2014, "Understanding
// the Masking-Shadowing Function in Microfacet-Based BRDFs". sin²θ comes from the x and y
// components rather than 1 − cos², which cancels for the sharp lobes that matter most.

/// D(h) = α² / (π (sin²θ + α² cos²θ)²); Bevy's `D_GGX` in another arrangement.
fn ggx_d(alpha: f32, h: vec3<f32>) -> f32 {
    let a2 = alpha * alpha;
    let s = dot(h.xy, h.xy) + a2 * h.z * h.z;
    return a2 / (PI * s * s);
}

/// |w|·√(1 + α² tan²θ) for unit w: the term both Λ and the visible-normal density share.
fn ggx_t(alpha: f32, w: vec3<f32>) -> f32 {
    return sqrt(alpha * alpha * dot(w.xy, w.xy) + w.z * w.z);
}

/// Smith G1 = 2|cos θ| / (|cos θ| + t).
fn ggx_g1(alpha: f32, w: vec3<f32>) -> f32 {
    let c = abs(w.z);
    return 2.0 * c / (c + ggx_t(alpha, w));
}

/// Height-correlated G2 = 1 / (1 + Λ(wo) + Λ(wi)) = 2 μo μi / (μi t_o + μo t_i). Divided by
/// 4 μo μi this is Bevy's `V_SmithGGXCorrelated`.
fn ggx_g2(alpha: f32, wo: vec3<f32>, wi: vec3<f32>) -> f32 {
    let mo = abs(wo.z);
    let mi = abs(wi.z);
    let denominator = mi * ggx_t(alpha, wo) + mo * ggx_t(alpha, wi);
    return select(0.0, 2.0 * mo * mi / denominator, denominator > 0.0);
}

/// The spherical-cap bound k of Eto & Tokuyoshi, "Bounded VNDF Sampling for Smith-GGX
/// Reflections", SIGGRAPH Asia 2023, eqs. 5–6 (isotropic, wo.z ≥ 0). Visible normals whose
/// mirror direction is certainly under the horizon are never drawn; k = 1 draws them all.
fn ggx_bounded_k(alpha: f32, wo: vec3<f32>) -> f32 {
    let a = min(alpha, 1.0);
    let a2 = a * a;
    let s = 1.0 + length(wo.xy);
    let s2 = s * s;
    return (1.0 - a2) * s2 / (s2 + a2 * wo.z * wo.z);
}

/// A visible normal for `wo` (wo.z > 0) by the spherical-cap method of Dupuy & Benyoub,
/// "Sampling Visible GGX Normals with Spherical Caps", HPG 2023, with the cap shrunk by `k`
/// (1: the whole visible hemisphere).
fn ggx_sample_visible_normal(alpha: f32, wo: vec3<f32>, u: vec2<f32>, k: f32) -> vec3<f32> {
    let i = normalize(vec3(wo.xy * alpha, wo.z));
    let phi = 2.0 * PI * u.x;
    let b = k * i.z;
    let z = (1.0 - u.y) * (1.0 + b) - b;
    let sin_theta = sqrt(saturate(1.0 - z * z));
    let m = i + vec3(sin_theta * cos(phi), sin_theta * sin(phi), z);
    let h = vec3(m.xy * alpha, m.z);
    let len2 = dot(h, h);
    // m = 0 only where the cap's sample is the antipode of i, a set of measure zero.
    return select(vec3(0.0, 0.0, 1.0), h * inverseSqrt(len2), len2 > 1e-30);
}

/// Density of the mirror direction of a visible normal drawn with cap bound `k`:
/// D(h) / (2 (k μo + t_o)) (Eto & Tokuyoshi, eq. 8 times the reflection Jacobian 1/(4 wo·h)).
fn ggx_reflection_pdf_k(alpha: f32, wo: vec3<f32>, h: vec3<f32>, k: f32) -> f32 {
    return ggx_d(alpha, h) / (2.0 * (k * wo.z + ggx_t(alpha, wo)));
}

/// Density of the visible normal h itself: G1(wo) (wo·h) D(h) / μo = 2 (wo·h) D / (μo + t_o)
/// (Heitz 2018, "Sampling the GGX Distribution of Visible Normals", JCGT).
fn ggx_visible_normal_pdf(alpha: f32, wo: vec3<f32>, h: vec3<f32>) -> f32 {
    return 2.0 * max(dot(wo, h), 0.0) * ggx_d(alpha, h) / (wo.z + ggx_t(alpha, wo));
}

// ---------------------------------------------------------------------------------------------
// GGX reflection with Schlick Fresnel: the specular lobe of StandardMaterial.

fn ggx_reflection_eval(alpha: f32, f0: vec3<f32>, wo: vec3<f32>, wi: vec3<f32>) -> vec3<f32> {
    if wo.z <= 0.0 || wi.z <= 0.0 || alpha < DELTA_ALPHA {
        return vec3(0.0);
    }
    let h = normalize(wo + wi);
    let g2 = ggx_g2(alpha, wo, wi);
    return fresnel_schlick(f0, dot(wo, h)) * (ggx_d(alpha, h) * g2 / (4.0 * wo.z * wi.z));
}

fn ggx_reflection_pdf(alpha: f32, wo: vec3<f32>, wi: vec3<f32>) -> f32 {
    if wo.z <= 0.0 || wi.z <= 0.0 || alpha < DELTA_ALPHA {
        return 0.0;
    }
    let h = normalize(wo + wi);
    return ggx_reflection_pdf_k(alpha, wo, h, ggx_bounded_k(alpha, wo));
}

fn ggx_reflection_sample(alpha: f32, f0: vec3<f32>, wo: vec3<f32>, u: vec2<f32>) -> BsdfSample {
    if wo.z <= 0.0 {
        return invalid_sample();
    }
    var s: BsdfSample;
    if alpha < DELTA_ALPHA {
        s.wi = mirror(wo);
        s.pdf = 1.0;
        s.f = fresnel_schlick(f0, wo.z) / wo.z;
        s.flags = BSDF_FLAG_REFLECTION | BSDF_FLAG_DELTA;
        return s;
    }
    let h = ggx_sample_visible_normal(alpha, wo, u, ggx_bounded_k(alpha, wo));
    s.wi = reflect(-wo, h);
    if s.wi.z <= 0.0 {
        return invalid_sample();
    }
    s.f = ggx_reflection_eval(alpha, f0, wo, s.wi);
    s.pdf = ggx_reflection_pdf(alpha, wo, s.wi);
    s.flags = BSDF_FLAG_REFLECTION;
    return s;
}

/// Single-scattering directional albedo E(μ, α) of GGX with F = 1, from the table
/// `scene::energy` integrates at startup, bilinear over (μ, perceptual roughness) on a grid
/// whose first and last nodes are 0 and 1.
fn ggx_directional_albedo(mu: f32, perceptual_roughness: f32) -> f32 {
    let last = f32(SPECULAR_ALBEDO_SIZE - 1u);
    let p = clamp(vec2(mu, perceptual_roughness), vec2(0.0), vec2(1.0)) * last;
    let i0 = vec2<u32>(floor(p));
    let i1 = min(i0 + 1u, vec2(SPECULAR_ALBEDO_SIZE - 1u));
    let f = p - floor(p);
    let e00 = specular_albedo_at(i0.x, i0.y);
    let e10 = specular_albedo_at(i1.x, i0.y);
    let e01 = specular_albedo_at(i0.x, i1.y);
    let e11 = specular_albedo_at(i1.x, i1.y);
    return mix(mix(e00, e10, f.x), mix(e01, e11, f.x), f.y);
}

fn specular_albedo_at(mu_index: u32, roughness_index: u32) -> f32 {
    return textureLoad(specular_albedo, vec2(mu_index, roughness_index), 0).r;
}

/// The multiple-scattering factor 1 + F0 (1/E(μo) − 1) that restores the energy single
/// scattering loses (Fdez-Agüera 2019, "A Multiple-Scattering Microfacet Model for Real-Time
/// Image-based Lighting"; Filament §4.7.2; Bevy's `specular_multiscatter`). With F0 = 1 the
/// lobe's albedo becomes exactly 1.
fn ggx_energy_compensation(f0: vec3<f32>, mu: f32, perceptual_roughness: f32) -> vec3<f32> {
    let e = max(ggx_directional_albedo(mu, perceptual_roughness), 1e-3);
    return 1.0 + f0 * (1.0 / e - 1.0);
}

// ---------------------------------------------------------------------------------------------
// Rough dielectric (Walter et al. 2007, "Microfacet Models for Refraction through Rough
// Surfaces", in pbrt-v4's arrangement). `eta` = n_t / n_i for light leaving the wo side.
// Reflection or refraction is chosen with probability F, so the sampled weight is F-free.

/// The generalised half vector of (wo, wi), facing +z, or 0 where the pair is impossible.
fn dielectric_half_vector(wo: vec3<f32>, wi: vec3<f32>, eta: f32) -> vec3<f32> {
    let reflect = wi.z > 0.0;
    var h = select(wo + wi * eta, wo + wi, reflect);
    let len2 = dot(h, h);
    if len2 <= 1e-20 {
        return vec3(0.0);
    }
    h *= inverseSqrt(len2);
    h = select(h, -h, h.z < 0.0);
    // Back-facing microfacets contribute nothing.
    if dot(wo, h) <= 0.0 || (reflect && dot(wi, h) <= 0.0) || (!reflect && dot(wi, h) >= 0.0) {
        return vec3(0.0);
    }
    return h;
}

fn dielectric_eval(alpha: f32, eta: f32, wo: vec3<f32>, wi: vec3<f32>) -> vec3<f32> {
    if wo.z <= 0.0 || wi.z == 0.0 || alpha < DELTA_ALPHA || eta == 1.0 {
        return vec3(0.0);
    }
    let h = dielectric_half_vector(wo, wi, eta);
    if h.z <= 0.0 {
        return vec3(0.0);
    }
    let f = fresnel_dielectric(dot(wo, h), eta);
    let dg = ggx_d(alpha, h) * ggx_g2(alpha, wo, wi);
    if wi.z > 0.0 {
        return vec3(f * dg / (4.0 * wo.z * wi.z));
    }
    let denominator = dot(wi, h) + dot(wo, h) / eta;
    // Radiance is compressed by (n_i / n_t)² on the way through (pbrt-v4, TransportMode::Radiance).
    let ft = (1.0 - f) * dg * abs(dot(wi, h) * dot(wo, h) / (wo.z * wi.z * denominator * denominator));
    return vec3(ft / (eta * eta));
}

fn dielectric_pdf(alpha: f32, eta: f32, wo: vec3<f32>, wi: vec3<f32>) -> f32 {
    if wo.z <= 0.0 || wi.z == 0.0 || alpha < DELTA_ALPHA || eta == 1.0 {
        return 0.0;
    }
    let h = dielectric_half_vector(wo, wi, eta);
    if h.z <= 0.0 {
        return 0.0;
    }
    let f = fresnel_dielectric(dot(wo, h), eta);
    let pdf_h = ggx_visible_normal_pdf(alpha, wo, h);
    if wi.z > 0.0 {
        return f * pdf_h / (4.0 * dot(wo, h));
    }
    let denominator = dot(wi, h) + dot(wo, h) / eta;
    return (1.0 - f) * pdf_h * abs(dot(wi, h)) / (denominator * denominator);
}

fn dielectric_sample(alpha: f32, eta: f32, wo: vec3<f32>, u: vec3<f32>) -> BsdfSample {
    if wo.z <= 0.0 {
        return invalid_sample();
    }
    var s: BsdfSample;
    if alpha < DELTA_ALPHA || eta == 1.0 {
        let f = fresnel_dielectric(wo.z, eta);
        if u.z < f {
            s.wi = mirror(wo);
            s.pdf = f;
            s.f = vec3(f / wo.z);
            s.flags = BSDF_FLAG_REFLECTION | BSDF_FLAG_DELTA;
        } else {
            let t = refract_direction(wo, vec3(0.0, 0.0, 1.0), eta);
            s.wi = t.xyz;
            s.pdf = 1.0 - f;
            s.f = vec3((1.0 - f) / (abs(t.z) * eta * eta));
            s.flags = BSDF_FLAG_TRANSMISSION | BSDF_FLAG_DELTA;
        }
        return s;
    }
    let h = ggx_sample_visible_normal(alpha, wo, u.xy, 1.0);
    let f = fresnel_dielectric(dot(wo, h), eta);
    if u.z < f {
        s.wi = reflect(-wo, h);
        s.flags = BSDF_FLAG_REFLECTION;
        if s.wi.z <= 0.0 {
            return invalid_sample();
        }
    } else {
        let t = refract_direction(wo, h, eta);
        s.wi = t.xyz;
        s.flags = BSDF_FLAG_TRANSMISSION;
        if t.w == 0.0 || s.wi.z >= 0.0 {
            return invalid_sample();
        }
    }
    s.f = dielectric_eval(alpha, eta, wo, s.wi);
    s.pdf = dielectric_pdf(alpha, eta, wo, s.wi);
    return s;
}

// ---------------------------------------------------------------------------------------------
// Thin-walled dielectric (a sheet, StandardMaterial's thickness = 0): GGX reflection with the
// slab's reflectance 2R/(1+R), and transmission that leaves along the mirror image of the
// reflection through the sheet's plane, since the two refractions cancel. `ior` is the sheet's.

fn thin_dielectric_eval(alpha: f32, ior: f32, wo: vec3<f32>, wi: vec3<f32>) -> vec3<f32> {
    if wo.z <= 0.0 || wi.z == 0.0 || alpha < DELTA_ALPHA {
        return vec3(0.0);
    }
    let wr = vec3(wi.xy, abs(wi.z));
    let h = normalize(wo + wr);
    let r = thin_slab_reflectance(fresnel_dielectric(dot(wo, h), ior));
    let lobe = ggx_d(alpha, h) * ggx_g2(alpha, wo, wr) / (4.0 * wo.z * wr.z);
    return vec3(lobe * select(1.0 - r, r, wi.z > 0.0));
}

fn thin_dielectric_pdf(alpha: f32, ior: f32, wo: vec3<f32>, wi: vec3<f32>) -> f32 {
    if wo.z <= 0.0 || wi.z == 0.0 || alpha < DELTA_ALPHA {
        return 0.0;
    }
    let wr = vec3(wi.xy, abs(wi.z));
    let h = normalize(wo + wr);
    let r = thin_slab_reflectance(fresnel_dielectric(dot(wo, h), ior));
    return ggx_reflection_pdf_k(alpha, wo, h, ggx_bounded_k(alpha, wo)) * select(1.0 - r, r, wi.z > 0.0);
}

fn thin_dielectric_sample(alpha: f32, ior: f32, wo: vec3<f32>, u: vec3<f32>) -> BsdfSample {
    if wo.z <= 0.0 {
        return invalid_sample();
    }
    var s: BsdfSample;
    if alpha < DELTA_ALPHA {
        let r = thin_slab_reflectance(fresnel_dielectric(wo.z, ior));
        let reflected = u.z < r;
        s.wi = select(-wo, mirror(wo), reflected);
        s.pdf = select(1.0 - r, r, reflected);
        s.f = vec3(s.pdf / wo.z);
        s.flags = select(BSDF_FLAG_TRANSMISSION, BSDF_FLAG_REFLECTION, reflected) | BSDF_FLAG_DELTA;
        return s;
    }
    let h = ggx_sample_visible_normal(alpha, wo, u.xy, ggx_bounded_k(alpha, wo));
    var wi = reflect(-wo, h);
    if wi.z <= 0.0 {
        return invalid_sample();
    }
    let r = thin_slab_reflectance(fresnel_dielectric(dot(wo, h), ior));
    s.flags = BSDF_FLAG_REFLECTION;
    if u.z >= r {
        wi.z = -wi.z;
        s.flags = BSDF_FLAG_TRANSMISSION;
    }
    s.wi = wi;
    s.f = thin_dielectric_eval(alpha, ior, wo, wi);
    s.pdf = thin_dielectric_pdf(alpha, ior, wo, wi);
    return s;
}

// ---------------------------------------------------------------------------------------------
// StandardMaterial: Lambert diffuse plus compensated GGX reflection, added as Bevy's raster adds
// them, a Lambert transmission lobe (diffuse_transmission), and a dielectric interface weighted
// by specular_transmission · (1 − metallic). Sampling picks one lobe by its estimated albedo
// and returns the density of the whole mixture, so that every non-delta lobe is MIS-ready.

/// What every evaluation at one hit shares, since it depends on wo only: the probabilities of
/// picking (diffuse, specular, dielectric, diffuse transmission), from each lobe's albedo
/// estimated at wo, and the specular lobe's weight times its energy compensation. Computed once
/// per hit (`material_lobes`), so light samples and the BSDF sample do not repeat the Fresnel
/// terms and the table lookup.
struct Lobes {
    probabilities: vec4<f32>,
    specular_scale: vec3<f32>,
}

fn material_lobes(m: ShadingMaterial, wo: vec3<f32>) -> Lobes {
    let specular = (1.0 - m.transmission) * luminance(fresnel_schlick(m.normal_reflectance, wo.z));
    var dielectric = 0.0;
    if m.transmission > 0.0 {
        var f = fresnel_dielectric(wo.z, m.eta);
        if m.thin != 0u {
            f = thin_slab_reflectance(f);
        }
        dielectric = m.transmission * (f + (1.0 - f) * max(luminance(m.base_color), 0.05));
    }
    let w = vec4(luminance(m.diffuse), specular, dielectric, luminance(m.diffuse_transmission));
    let total = w.x + w.y + w.z + w.w;
    var lobes: Lobes;
    lobes.probabilities = select(vec4(0.0), w / total, total > 0.0);
    // A lobe with no albedo (reflectance 0, or full transmission) costs nothing below.
    lobes.specular_scale = vec3(0.0);
    if specular > 0.0 && m.alpha >= DELTA_ALPHA {
        lobes.specular_scale = (1.0 - m.transmission) * ggx_energy_compensation(m.normal_reflectance, wo.z, m.perceptual_roughness);
    } else if specular > 0.0 {
        // A mirror loses nothing to multiple scattering.
        lobes.specular_scale = vec3(1.0 - m.transmission);
    }
    return lobes;
}

fn dielectric_lobe_eval(m: ShadingMaterial, wo: vec3<f32>, wi: vec3<f32>) -> vec3<f32> {
    var f: vec3<f32>;
    if m.thin != 0u {
        f = thin_dielectric_eval(m.alpha, m.eta, wo, wi);
    } else {
        f = dielectric_eval(m.alpha, m.eta, wo, wi);
    }
    return m.transmission * f * select(m.base_color, vec3(1.0), wi.z > 0.0);
}

fn dielectric_lobe_pdf(m: ShadingMaterial, wo: vec3<f32>, wi: vec3<f32>) -> f32 {
    if m.thin != 0u {
        return thin_dielectric_pdf(m.alpha, m.eta, wo, wi);
    }
    return dielectric_pdf(m.alpha, m.eta, wo, wi);
}

/// The non-delta part of the material's BSDF, given the hit's `material_lobes`.
fn material_eval_lobes(m: ShadingMaterial, lobes: Lobes, wo: vec3<f32>, wi: vec3<f32>) -> vec3<f32> {
    if wo.z <= 0.0 || wi.z == 0.0 {
        return vec3(0.0);
    }
    let p = lobes.probabilities;
    var f = vec3(0.0);
    if wi.z > 0.0 {
        f = m.diffuse * INV_PI;
        if p.y > 0.0 {
            f += lobes.specular_scale * ggx_reflection_eval(m.alpha, m.normal_reflectance, wo, wi);
        }
    } else {
        f = m.diffuse_transmission * INV_PI;
    }
    if p.z > 0.0 {
        f += dielectric_lobe_eval(m, wo, wi);
    }
    return f;
}

/// The density with which `material_sample` draws wi, over its non-delta lobes.
fn material_pdf_lobes(m: ShadingMaterial, lobes: Lobes, wo: vec3<f32>, wi: vec3<f32>) -> f32 {
    if wo.z <= 0.0 || wi.z == 0.0 {
        return 0.0;
    }
    let p = lobes.probabilities;
    var pdf = 0.0;
    if wi.z > 0.0 {
        pdf = p.x * cosine_hemisphere_pdf(wi.z);
        if p.y > 0.0 {
            pdf += p.y * ggx_reflection_pdf(m.alpha, wo, wi);
        }
    } else {
        pdf = p.w * cosine_hemisphere_pdf(-wi.z);
    }
    if p.z > 0.0 {
        pdf += p.z * dielectric_lobe_pdf(m, wo, wi);
    }
    return pdf;
}

/// Draws wi: u.z picks the lobe, and its remainder drives the dielectric's reflect-or-refract
/// choice.
fn material_sample_lobes(m: ShadingMaterial, lobes: Lobes, wo: vec3<f32>, u: vec3<f32>) -> BsdfSample {
    if wo.z <= 0.0 {
        return invalid_sample();
    }
    let p = lobes.probabilities;
    var s: BsdfSample;
    let c1 = p.x;
    let c2 = c1 + p.y;
    let c3 = c2 + p.z;
    if u.z < c1 {
        s = lambert_sample(vec3(1.0), wo, u.xy);
    } else if u.z < c2 {
        s = ggx_reflection_sample(m.alpha, m.normal_reflectance, wo, u.xy);
        if (s.flags & BSDF_FLAG_DELTA) != 0u {
            s.f *= lobes.specular_scale;
            s.pdf *= p.y;
            return s;
        }
    } else if u.z < c3 {
        let v = vec3(u.xy, saturate((u.z - c2) / p.z));
        if m.thin != 0u {
            s = thin_dielectric_sample(m.alpha, m.eta, wo, v);
        } else {
            s = dielectric_sample(m.alpha, m.eta, wo, v);
        }
        if (s.flags & BSDF_FLAG_DELTA) != 0u {
            s.f *= m.transmission * select(m.base_color, vec3(1.0), s.wi.z > 0.0);
            s.pdf *= p.z;
            return s;
        }
    } else if p.w > 0.0 {
        s = lambert_sample(vec3(1.0), wo, u.xy);
        s.wi.z = -s.wi.z;
        s.flags = BSDF_FLAG_TRANSMISSION;
    } else {
        return invalid_sample();
    }
    if s.pdf <= 0.0 {
        return invalid_sample();
    }
    s.f = material_eval_lobes(m, lobes, wo, s.wi);
    s.pdf = material_pdf_lobes(m, lobes, wo, s.wi);
    s.flags = select(BSDF_FLAG_TRANSMISSION, BSDF_FLAG_REFLECTION, s.wi.z > 0.0);
    return s;
}

/// The eval/sample/pdf triple of the whole material, for one-off queries (the BSDF probe).
fn material_eval(m: ShadingMaterial, wo: vec3<f32>, wi: vec3<f32>) -> vec3<f32> {
    return material_eval_lobes(m, material_lobes(m, wo), wo, wi);
}

fn material_pdf(m: ShadingMaterial, wo: vec3<f32>, wi: vec3<f32>) -> f32 {
    return material_pdf_lobes(m, material_lobes(m, wo), wo, wi);
}

fn material_sample(m: ShadingMaterial, wo: vec3<f32>, u: vec3<f32>) -> BsdfSample {
    return material_sample_lobes(m, material_lobes(m, wo), wo, u);
}

/// Whether every lobe of the material is a delta lobe, so that light sampling cannot reach it.
fn material_is_delta(m: ShadingMaterial) -> bool {
    return m.alpha < DELTA_ALPHA && max(max(m.diffuse.x, m.diffuse.y), m.diffuse.z) <= 0.0
        && max(max(m.diffuse_transmission.x, m.diffuse_transmission.y), m.diffuse_transmission.z) <= 0.0;
}
