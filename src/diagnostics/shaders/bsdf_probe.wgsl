#import bevy_path_tracer::diagnostics_types::{ProbeQuery, ProbeResult, PROBE_LOBE_LAMBERT, PROBE_LOBE_GGX, PROBE_LOBE_DIELECTRIC, PROBE_LOBE_THIN_DIELECTRIC, PROBE_LOBE_MATERIAL, PROBE_LOBE_WRONG_PDF}
#import bevy_path_tracer::bsdf::{BsdfSample, lambert_eval, lambert_pdf, lambert_sample, ggx_reflection_eval, ggx_reflection_pdf, ggx_reflection_sample, ggx_reflection_pdf_k, dielectric_eval, dielectric_pdf, dielectric_sample, thin_dielectric_eval, thin_dielectric_pdf, thin_dielectric_sample, material_eval, material_pdf, material_sample}

// The BSDF lobes exposed to the CPU, for the statistical tests in tests/bsdf.rs: the same code
// the path tracer runs, driven by the test's random numbers.

@group(1) @binding(0) var<storage, read> queries: array<ProbeQuery>;
@group(1) @binding(1) var<storage, read_write> results: array<ProbeResult>;

fn lobe_sample(q: ProbeQuery) -> BsdfSample {
    let m = q.material;
    switch q.lobe {
        case PROBE_LOBE_LAMBERT: { return lambert_sample(m.diffuse, q.wo, q.u.xy); }
        case PROBE_LOBE_GGX, PROBE_LOBE_WRONG_PDF: { return ggx_reflection_sample(m.alpha, m.normal_reflectance, q.wo, q.u.xy); }
        case PROBE_LOBE_DIELECTRIC: { return dielectric_sample(m.alpha, m.eta, q.wo, q.u); }
        case PROBE_LOBE_THIN_DIELECTRIC: { return thin_dielectric_sample(m.alpha, m.eta, q.wo, q.u); }
        default: { return material_sample(m, q.wo, q.u); }
    }
}

fn lobe_eval(q: ProbeQuery, wi: vec3<f32>) -> vec3<f32> {
    let m = q.material;
    switch q.lobe {
        case PROBE_LOBE_LAMBERT: { return lambert_eval(m.diffuse, q.wo, wi); }
        case PROBE_LOBE_GGX, PROBE_LOBE_WRONG_PDF: { return ggx_reflection_eval(m.alpha, m.normal_reflectance, q.wo, wi); }
        case PROBE_LOBE_DIELECTRIC: { return dielectric_eval(m.alpha, m.eta, q.wo, wi); }
        case PROBE_LOBE_THIN_DIELECTRIC: { return thin_dielectric_eval(m.alpha, m.eta, q.wo, wi); }
        default: { return material_eval(m, q.wo, wi); }
    }
}

fn lobe_pdf(q: ProbeQuery, wi: vec3<f32>) -> f32 {
    let m = q.material;
    switch q.lobe {
        case PROBE_LOBE_LAMBERT: { return lambert_pdf(q.wo, wi); }
        case PROBE_LOBE_GGX: { return ggx_reflection_pdf(m.alpha, q.wo, wi); }
        case PROBE_LOBE_WRONG_PDF: {
            if wi.z <= 0.0 {
                return 0.0;
            }
            return ggx_reflection_pdf_k(m.alpha, q.wo, normalize(q.wo + wi), 1.0);
        }
        case PROBE_LOBE_DIELECTRIC: { return dielectric_pdf(m.alpha, m.eta, q.wo, wi); }
        case PROBE_LOBE_THIN_DIELECTRIC: { return thin_dielectric_pdf(m.alpha, m.eta, q.wo, wi); }
        default: { return material_pdf(m, q.wo, wi); }
    }
}

@compute @workgroup_size(64, 1, 1)
fn probe_bsdf(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let index = id.x + id.y * groups.x * 64u;
    if index >= arrayLength(&queries) {
        return;
    }
    let q = queries[index];
    let s = lobe_sample(q);
    var r: ProbeResult;
    r.sampled_wi = s.wi;
    r.sampled_pdf = s.pdf;
    r.sampled_f = s.f;
    r.sampled_flags = s.flags;
    r.resampled_f = lobe_eval(q, s.wi);
    r.resampled_pdf = lobe_pdf(q, s.wi);
    r.eval_f = lobe_eval(q, q.wi);
    r.eval_pdf = lobe_pdf(q, q.wi);
    results[index] = r;
}
