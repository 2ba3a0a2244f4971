#define_import_path bevy_path_tracer::bsdf

#import bevy_path_tracer::sampling::{INV_PI, sample_cosine_hemisphere, cosine_hemisphere_pdf}

// Every lobe follows one contract (pbrt-v4's BxDF): `*_eval(wo, wi)`, `*_sample(wo, u)` and
// `*_pdf(wo, wi)` in a local frame where +z is the shading normal, `wo` points to the viewer, and
// the random numbers come in as arguments so that tests can drive them. `f` excludes the cosine.

const BSDF_FLAG_REFLECTION: u32 = 1u;
const BSDF_FLAG_DELTA: u32 = 2u;

struct BsdfSample {
    wi: vec3<f32>,
    f: vec3<f32>,
    pdf: f32,
    flags: u32,
}

fn same_hemisphere(wo: vec3<f32>, wi: vec3<f32>) -> bool {
    return wo.z * wi.z > 0.0;
}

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
