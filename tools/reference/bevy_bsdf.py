"""bevy_path_tracer's StandardMaterial BSDF as a Mitsuba 3 `mi.BSDF` written with Dr.Jit.

Every function below is a transcription of the function of the same name in
`src/shaders/bsdf.wgsl` (and `resolve_surface` in `src/shaders/surface.wgsl`, `sample_texture` in
`src/shaders/textures.wgsl`); docs/MATERIALS.md derives the formulas. Local frames follow
bsdf.wgsl: +z is the shading normal on the viewer's side, `wo` points to the viewer, `wi` to
the light, `f` excludes the cosine. The Mitsuba wrapper converts: Mitsuba's `si.wi` is the
tracer's `wo`, Mitsuba's `wo` argument is the tracer's `wi`, and Mitsuba's eval returns
f * |cos|.

Import this module only after `mi.set_variant(...)`.
"""

import math

import drjit as dr
import mitsuba as mi
import numpy as np

import energy

PI = math.pi
INV_PI = 1.0 / math.pi

# JIT variants (llvm_ad_rgb, cuda_ad_rgb) hold tables in device arrays and gather from them;
# scalar variants (scalar_rgb) evaluate one lane at a time from numpy arrays.
IS_JIT = dr.is_jit_v(mi.Float)


def NOT(mask):
    """Logical not of a mask (Python's ~ turns a scalar variant's bool into an int)."""
    return ~mask if IS_JIT else (not mask)


def float_array(values):
    values = np.ascontiguousarray(values, dtype=np.float32).ravel()
    return mi.Float(values) if IS_JIT else values


def gather_float(array, index, active=True):
    if IS_JIT:
        return dr.gather(mi.Float, array, index, active)
    return float(array[int(index)])
DELTA_ALPHA = 1e-3

FLAG_REFLECTION = 1
FLAG_TRANSMISSION = 2
FLAG_DELTA = 4


def luminance(c):
    return c[0] * 0.2126 + c[1] * 0.7152 + c[2] * 0.0722


def saturate(x):
    return dr.clip(x, 0.0, 1.0)


def vec(x, y, z):
    return mi.Vector3f(x, y, z)


def normalize(v):
    return dr.normalize(v)


def mirror(wo):
    return vec(-wo.x, -wo.y, wo.z)


def reflect(e, n):
    """WGSL reflect(e, n) = e - 2 dot(n, e) n."""
    return e - 2.0 * dr.dot(n, e) * n


# ------------------------------------------------------------------------------------------
# Sampling helpers (sampling.wgsl)


def sample_concentric_disk(u):
    ox = 2.0 * u.x - 1.0
    oy = 2.0 * u.y - 1.0
    zero = (ox == 0.0) & (oy == 0.0)
    use_x = dr.abs(ox) > dr.abs(oy)
    safe_ox = dr.select(ox == 0.0, 1.0, ox)
    safe_oy = dr.select(oy == 0.0, 1.0, oy)
    r = dr.select(use_x, ox, oy)
    theta = dr.select(use_x, (PI / 4.0) * (oy / safe_ox), (PI / 2.0) - (PI / 4.0) * (ox / safe_oy))
    d = mi.Point2f(r * dr.cos(theta), r * dr.sin(theta))
    return dr.select(zero, mi.Point2f(0.0), d)


def sample_cosine_hemisphere(u):
    d = sample_concentric_disk(u)
    z = dr.sqrt(dr.maximum(0.0, 1.0 - dr.squared_norm(d)))
    return vec(d.x, d.y, z)


def cosine_hemisphere_pdf(cos_theta):
    return dr.maximum(cos_theta, 0.0) * INV_PI


# ------------------------------------------------------------------------------------------
# Fresnel


def schlick_weight(c):
    t = saturate(1.0 - c)
    t2 = t * t
    return t2 * t2 * t


def fresnel_schlick(f0, c):
    # f90 = saturate(dot(f0, vec3(50 * 0.33))), as bsdf.wgsl writes it.
    f90 = saturate((f0[0] + f0[1] + f0[2]) * (50.0 * 0.33))
    return f0 + (f90 - f0) * schlick_weight(c)


def fresnel_dielectric(cos_i, eta):
    c = saturate(cos_i)
    sin2_t = (1.0 - c * c) / (eta * eta)
    tir = sin2_t >= 1.0
    cos_t = dr.sqrt(dr.maximum(1.0 - sin2_t, 0.0))
    r_par = (eta * c - cos_t) / (eta * c + cos_t)
    r_perp = (c - eta * cos_t) / (c + eta * cos_t)
    return dr.select(tir, 1.0, 0.5 * (r_par * r_par + r_perp * r_perp))


def thin_slab_reflectance(r):
    return 2.0 * r / (1.0 + r)


def refract_direction(wo, h, eta):
    """(direction, ok): ok is False under total internal reflection."""
    c = dr.dot(wo, h)
    sin2_t = (1.0 - c * c) / (eta * eta)
    ok = sin2_t < 1.0
    cos_t = dr.sqrt(dr.maximum(1.0 - sin2_t, 0.0))
    d = normalize(-wo / eta + (c / eta - cos_t) * h)
    return dr.select(ok, d, vec(0.0, 0.0, 0.0)), ok


# ------------------------------------------------------------------------------------------
# GGX


def ggx_d(alpha, h):
    a2 = alpha * alpha
    s = h.x * h.x + h.y * h.y + a2 * h.z * h.z
    return a2 / (PI * s * s)


def ggx_t(alpha, w):
    return dr.sqrt(alpha * alpha * (w.x * w.x + w.y * w.y) + w.z * w.z)


def ggx_g2(alpha, wo, wi):
    mo = dr.abs(wo.z)
    mi_ = dr.abs(wi.z)
    den = mi_ * ggx_t(alpha, wo) + mo * ggx_t(alpha, wi)
    return dr.select(den > 0.0, 2.0 * mo * mi_ / dr.select(den > 0.0, den, 1.0), 0.0)


def ggx_bounded_k(alpha, wo):
    a = dr.minimum(alpha, 1.0)
    a2 = a * a
    s = 1.0 + dr.sqrt(wo.x * wo.x + wo.y * wo.y)
    s2 = s * s
    return (1.0 - a2) * s2 / (s2 + a2 * wo.z * wo.z)


def ggx_sample_visible_normal(alpha, wo, u, k):
    i = normalize(vec(wo.x * alpha, wo.y * alpha, wo.z))
    phi = 2.0 * PI * u.x
    b = k * i.z
    z = (1.0 - u.y) * (1.0 + b) - b
    sin_theta = dr.sqrt(saturate(1.0 - z * z))
    m = i + vec(sin_theta * dr.cos(phi), sin_theta * dr.sin(phi), z)
    h = vec(m.x * alpha, m.y * alpha, m.z)
    len2 = dr.squared_norm(h)
    ok = len2 > 1e-30
    return dr.select(ok, h * dr.rsqrt(dr.select(ok, len2, 1.0)), vec(0.0, 0.0, 1.0))


def ggx_reflection_pdf_k(alpha, wo, h, k):
    return ggx_d(alpha, h) / (2.0 * (k * wo.z + ggx_t(alpha, wo)))


def ggx_visible_normal_pdf(alpha, wo, h):
    return 2.0 * dr.maximum(dr.dot(wo, h), 0.0) * ggx_d(alpha, h) / (wo.z + ggx_t(alpha, wo))


def ggx_reflection_eval(alpha, f0, wo, wi):
    ok = (wo.z > 0.0) & (wi.z > 0.0) & (alpha >= DELTA_ALPHA)
    h = normalize(wo + wi)
    g2 = ggx_g2(alpha, wo, wi)
    f = fresnel_schlick(f0, dr.dot(wo, h)) * (ggx_d(alpha, h) * g2 / (4.0 * wo.z * wi.z))
    return dr.select(ok, f, mi.Color3f(0.0))


def ggx_reflection_pdf(alpha, wo, wi):
    ok = (wo.z > 0.0) & (wi.z > 0.0) & (alpha >= DELTA_ALPHA)
    h = normalize(wo + wi)
    return dr.select(ok, ggx_reflection_pdf_k(alpha, wo, h, ggx_bounded_k(alpha, wo)), 0.0)


class Sample:
    """A BsdfSample: wi, f, pdf, flags (Python int bits in a UInt32), valid."""

    def __init__(self, wi, f, pdf, flags, valid):
        self.wi, self.f, self.pdf, self.flags, self.valid = wi, f, pdf, flags, valid


def select_sample(cond, a, b):
    return Sample(dr.select(cond, a.wi, b.wi), dr.select(cond, a.f, b.f),
                  dr.select(cond, a.pdf, b.pdf), dr.select(cond, a.flags, b.flags),
                  dr.select(cond, a.valid, b.valid))


def ggx_reflection_sample(alpha, f0, wo, u):
    delta = alpha < DELTA_ALPHA
    wz = dr.select(wo.z > 0.0, wo.z, 1.0)
    d = Sample(mirror(wo), fresnel_schlick(f0, wo.z) / wz, mi.Float(1.0),
               mi.UInt32(FLAG_REFLECTION | FLAG_DELTA), wo.z > 0.0)
    h = ggx_sample_visible_normal(alpha, wo, u, ggx_bounded_k(alpha, wo))
    wi = reflect(-wo, h)
    ok = (wo.z > 0.0) & (wi.z > 0.0)
    s = Sample(wi, ggx_reflection_eval(alpha, f0, wo, wi), ggx_reflection_pdf(alpha, wo, wi),
               mi.UInt32(FLAG_REFLECTION), ok)
    return select_sample(delta, d, s)


class AlbedoTable:
    """E(mu, alpha) from energy.py, on the device, read as `ggx_directional_albedo` reads it."""

    def __init__(self):
        t = energy.table()
        self.n = t.shape[0]
        self.values = float_array(t.ravel())  # row-major by roughness

    def lookup(self, mu, perceptual_roughness):
        last = float(self.n - 1)
        px = saturate(mu) * last
        py = saturate(perceptual_roughness) * last
        x0 = mi.UInt32(dr.floor(px))
        y0 = mi.UInt32(dr.floor(py))
        x1 = dr.minimum(x0 + 1, self.n - 1)
        y1 = dr.minimum(y0 + 1, self.n - 1)
        fx = px - dr.floor(px)
        fy = py - dr.floor(py)
        g = lambda x, y: gather_float(self.values, y * self.n + x)
        e00, e10, e01, e11 = g(x0, y0), g(x1, y0), g(x0, y1), g(x1, y1)
        return dr.lerp(dr.lerp(e00, e10, fx), dr.lerp(e01, e11, fx), fy)


_TABLE = None


def albedo_table():
    global _TABLE
    if _TABLE is None:
        _TABLE = AlbedoTable()
    return _TABLE


def ggx_energy_compensation(f0, mu, perceptual_roughness):
    e = dr.maximum(albedo_table().lookup(mu, perceptual_roughness), 1e-3)
    return 1.0 + f0 * (1.0 / e - 1.0)


# ------------------------------------------------------------------------------------------
# Rough dielectric (Walter et al. 2007, pbrt-v4's arrangement)


def dielectric_half_vector(wo, wi, eta):
    refl = wi.z > 0.0
    h = dr.select(refl, wo + wi, wo + wi * eta)
    len2 = dr.squared_norm(h)
    ok = len2 > 1e-20
    h = h * dr.rsqrt(dr.select(ok, len2, 1.0))
    h = dr.select(h.z < 0.0, -h, h)
    bad = (dr.dot(wo, h) <= 0.0) | (refl & (dr.dot(wi, h) <= 0.0)) | (NOT(refl) & (dr.dot(wi, h) >= 0.0))
    ok &= NOT(bad)
    return dr.select(ok, h, vec(0.0, 0.0, 0.0))


def dielectric_eval(alpha, eta, wo, wi):
    ok = (wo.z > 0.0) & (wi.z != 0.0) & (alpha >= DELTA_ALPHA) & (eta != 1.0)
    h = dielectric_half_vector(wo, wi, eta)
    ok &= h.z > 0.0
    f = fresnel_dielectric(dr.dot(wo, h), eta)
    dg = ggx_d(alpha, h) * ggx_g2(alpha, wo, wi)
    refl = f * dg / (4.0 * wo.z * wi.z)
    den = dr.dot(wi, h) + dr.dot(wo, h) / eta
    ft = (1.0 - f) * dg * dr.abs(dr.dot(wi, h) * dr.dot(wo, h) / (wo.z * wi.z * den * den))
    v = dr.select(wi.z > 0.0, refl, ft / (eta * eta))
    return mi.Color3f(dr.select(ok, v, 0.0))


def dielectric_pdf(alpha, eta, wo, wi):
    ok = (wo.z > 0.0) & (wi.z != 0.0) & (alpha >= DELTA_ALPHA) & (eta != 1.0)
    h = dielectric_half_vector(wo, wi, eta)
    ok &= h.z > 0.0
    f = fresnel_dielectric(dr.dot(wo, h), eta)
    pdf_h = ggx_visible_normal_pdf(alpha, wo, h)
    refl = f * pdf_h / (4.0 * dr.dot(wo, h))
    den = dr.dot(wi, h) + dr.dot(wo, h) / eta
    tr = (1.0 - f) * pdf_h * dr.abs(dr.dot(wi, h)) / (den * den)
    return dr.select(ok, dr.select(wi.z > 0.0, refl, tr), 0.0)


def dielectric_sample(alpha, eta, wo, u):
    wz = dr.select(wo.z > 0.0, wo.z, 1.0)
    # Smooth interface (or index-matched): delta lobes.
    fs = fresnel_dielectric(wo.z, eta)
    t_dir, _ = refract_direction(wo, vec(0.0, 0.0, 1.0), eta)
    tz = dr.select(t_dir.z != 0.0, dr.abs(t_dir.z), 1.0)
    d_refl = Sample(mirror(wo), mi.Color3f(fs / wz), fs,
                    mi.UInt32(FLAG_REFLECTION | FLAG_DELTA), wo.z > 0.0)
    d_tran = Sample(t_dir, mi.Color3f((1.0 - fs) / (tz * eta * eta)), 1.0 - fs,
                    mi.UInt32(FLAG_TRANSMISSION | FLAG_DELTA), wo.z > 0.0)
    d = select_sample(u.z < fs, d_refl, d_tran)
    # Rough interface.
    h = ggx_sample_visible_normal(alpha, wo, mi.Point2f(u.x, u.y), 1.0)
    f = fresnel_dielectric(dr.dot(wo, h), eta)
    choose_refl = u.z < f
    wr = reflect(-wo, h)
    wt, t_ok = refract_direction(wo, h, eta)
    wi = dr.select(choose_refl, wr, wt)
    ok = (wo.z > 0.0) & dr.select(choose_refl, wr.z > 0.0, t_ok & (wt.z < 0.0))
    s = Sample(wi, dielectric_eval(alpha, eta, wo, wi), dielectric_pdf(alpha, eta, wo, wi),
               dr.select(choose_refl, mi.UInt32(FLAG_REFLECTION), mi.UInt32(FLAG_TRANSMISSION)), ok)
    return select_sample((alpha < DELTA_ALPHA) | (eta == 1.0), d, s)


# ------------------------------------------------------------------------------------------
# Thin-walled dielectric


def thin_dielectric_eval(alpha, ior, wo, wi):
    ok = (wo.z > 0.0) & (wi.z != 0.0) & (alpha >= DELTA_ALPHA)
    wr = vec(wi.x, wi.y, dr.abs(wi.z))
    h = normalize(wo + wr)
    r = thin_slab_reflectance(fresnel_dielectric(dr.dot(wo, h), ior))
    lobe = ggx_d(alpha, h) * ggx_g2(alpha, wo, wr) / (4.0 * wo.z * wr.z)
    return mi.Color3f(dr.select(ok, lobe * dr.select(wi.z > 0.0, r, 1.0 - r), 0.0))


def thin_dielectric_pdf(alpha, ior, wo, wi):
    ok = (wo.z > 0.0) & (wi.z != 0.0) & (alpha >= DELTA_ALPHA)
    wr = vec(wi.x, wi.y, dr.abs(wi.z))
    h = normalize(wo + wr)
    r = thin_slab_reflectance(fresnel_dielectric(dr.dot(wo, h), ior))
    p = ggx_reflection_pdf_k(alpha, wo, h, ggx_bounded_k(alpha, wo)) * dr.select(wi.z > 0.0, r, 1.0 - r)
    return dr.select(ok, p, 0.0)


def thin_dielectric_sample(alpha, ior, wo, u):
    wz = dr.select(wo.z > 0.0, wo.z, 1.0)
    r0 = thin_slab_reflectance(fresnel_dielectric(wo.z, ior))
    reflected = u.z < r0
    p0 = dr.select(reflected, r0, 1.0 - r0)
    d = Sample(dr.select(reflected, mirror(wo), -wo), mi.Color3f(p0 / wz), p0,
               dr.select(reflected, mi.UInt32(FLAG_REFLECTION | FLAG_DELTA),
                         mi.UInt32(FLAG_TRANSMISSION | FLAG_DELTA)), wo.z > 0.0)
    h = ggx_sample_visible_normal(alpha, wo, mi.Point2f(u.x, u.y), ggx_bounded_k(alpha, wo))
    wi = reflect(-wo, h)
    ok = (wo.z > 0.0) & (wi.z > 0.0)
    r = thin_slab_reflectance(fresnel_dielectric(dr.dot(wo, h), ior))
    trans = u.z >= r
    wi = vec(wi.x, wi.y, dr.select(trans, -wi.z, wi.z))
    s = Sample(wi, thin_dielectric_eval(alpha, ior, wo, wi), thin_dielectric_pdf(alpha, ior, wo, wi),
               dr.select(trans, mi.UInt32(FLAG_TRANSMISSION), mi.UInt32(FLAG_REFLECTION)), ok)
    return select_sample(alpha < DELTA_ALPHA, d, s)


# ------------------------------------------------------------------------------------------
# StandardMaterial


class ShadingMaterial:
    """types.wgsl's ShadingMaterial, per lane."""

    def __init__(self, base_color, alpha, diffuse, perceptual_roughness, normal_reflectance,
                 transmission, diffuse_transmission, eta, thin):
        self.base_color = base_color
        self.alpha = alpha
        self.diffuse = diffuse
        self.perceptual_roughness = perceptual_roughness
        self.normal_reflectance = normal_reflectance
        self.transmission = transmission
        self.diffuse_transmission = diffuse_transmission
        self.eta = eta
        self.thin = thin  # mi.Bool


class Lobes:
    def __init__(self, p, specular_scale):
        self.p = p  # (diffuse, specular, dielectric, diffuse transmission)
        self.specular_scale = specular_scale


def material_lobes(m, wo):
    specular = (1.0 - m.transmission) * luminance(fresnel_schlick(m.normal_reflectance, wo.z))
    f = fresnel_dielectric(wo.z, m.eta)
    f = dr.select(m.thin, thin_slab_reflectance(f), f)
    dielectric = dr.select(
        m.transmission > 0.0,
        m.transmission * (f + (1.0 - f) * dr.maximum(luminance(m.base_color), 0.05)), 0.0)
    w = [luminance(m.diffuse), specular, dielectric, luminance(m.diffuse_transmission)]
    total = w[0] + w[1] + w[2] + w[3]
    safe = dr.select(total > 0.0, total, 1.0)
    p = [dr.select(total > 0.0, x / safe, 0.0) for x in w]
    comp = (1.0 - m.transmission) * ggx_energy_compensation(
        m.normal_reflectance, wo.z, m.perceptual_roughness)
    scale = dr.select(m.alpha >= DELTA_ALPHA, comp, mi.Color3f(1.0 - m.transmission))
    scale = dr.select(specular > 0.0, scale, mi.Color3f(0.0))
    return Lobes(p, scale)


def dielectric_lobe_eval(m, wo, wi):
    f = dr.select(m.thin, thin_dielectric_eval(m.alpha, m.eta, wo, wi),
                  dielectric_eval(m.alpha, m.eta, wo, wi))
    return m.transmission * f * dr.select(wi.z > 0.0, mi.Color3f(1.0), m.base_color)


def dielectric_lobe_pdf(m, wo, wi):
    return dr.select(m.thin, thin_dielectric_pdf(m.alpha, m.eta, wo, wi),
                     dielectric_pdf(m.alpha, m.eta, wo, wi))


def material_eval_lobes(m, lobes, wo, wi):
    ok = (wo.z > 0.0) & (wi.z != 0.0)
    p = lobes.p
    refl = m.diffuse * INV_PI + dr.select(
        p[1] > 0.0, lobes.specular_scale * ggx_reflection_eval(m.alpha, m.normal_reflectance, wo, wi),
        mi.Color3f(0.0))
    f = dr.select(wi.z > 0.0, refl, m.diffuse_transmission * INV_PI)
    f += dr.select(p[2] > 0.0, dielectric_lobe_eval(m, wo, wi), mi.Color3f(0.0))
    return dr.select(ok, f, mi.Color3f(0.0))


def material_pdf_lobes(m, lobes, wo, wi):
    ok = (wo.z > 0.0) & (wi.z != 0.0)
    p = lobes.p
    refl = p[0] * cosine_hemisphere_pdf(wi.z) + dr.select(
        p[1] > 0.0, p[1] * ggx_reflection_pdf(m.alpha, wo, wi), 0.0)
    pdf = dr.select(wi.z > 0.0, refl, p[3] * cosine_hemisphere_pdf(-wi.z))
    pdf += dr.select(p[2] > 0.0, p[2] * dielectric_lobe_pdf(m, wo, wi), 0.0)
    return dr.select(ok, pdf, 0.0)


def material_sample_lobes(m, lobes, wo, u):
    """u = (u.x, u.y, u.z): u.z picks the lobe. Returns a Sample (delta samples keep f / pdf)."""
    p = lobes.p
    c1 = p[0]
    c2 = c1 + p[1]
    c3 = c2 + p[2]
    u2 = mi.Point2f(u.x, u.y)
    b_diff = u.z < c1
    b_spec = NOT(b_diff) & (u.z < c2)
    b_diel = NOT(b_diff) & NOT(b_spec) & (u.z < c3)
    b_dt = NOT(b_diff) & NOT(b_spec) & NOT(b_diel) & (p[3] > 0.0)

    lam = sample_cosine_hemisphere(u2)
    lam_pdf = cosine_hemisphere_pdf(lam.z)
    # lambert_sample flips z when wo.z < 0; callers guarantee wo.z > 0.
    spec = ggx_reflection_sample(m.alpha, m.normal_reflectance, wo, u2)
    v = mi.Vector3f(u.x, u.y, saturate((u.z - c2) / dr.select(p[2] > 0.0, p[2], 1.0)))
    thin_s = thin_dielectric_sample(m.alpha, m.eta, wo, v)
    thick_s = dielectric_sample(m.alpha, m.eta, wo, v)
    diel = select_sample(m.thin, thin_s, thick_s)

    spec_delta = (spec.flags & FLAG_DELTA) != 0
    diel_delta = (diel.flags & FLAG_DELTA) != 0

    # The chosen lobe's own direction and validity.
    wi = dr.select(b_diff, lam, dr.select(b_spec, spec.wi, dr.select(b_diel, diel.wi, vec(lam.x, lam.y, -lam.z))))
    own_ok = dr.select(b_diff | b_dt, lam_pdf > 0.0,
                       dr.select(b_spec, spec.valid & (spec.pdf > 0.0), diel.valid & (diel.pdf > 0.0)))
    any_lobe = b_diff | b_spec | b_diel | b_dt
    valid = (wo.z > 0.0) & any_lobe & own_ok

    # Non-delta: the whole mixture's value and density.
    f = material_eval_lobes(m, lobes, wo, wi)
    pdf = material_pdf_lobes(m, lobes, wo, wi)
    flags = dr.select(wi.z > 0.0, mi.UInt32(FLAG_REFLECTION), mi.UInt32(FLAG_TRANSMISSION))

    # Delta lobes return their own weight.
    sd = b_spec & spec_delta
    f = dr.select(sd, spec.f * lobes.specular_scale, f)
    pdf = dr.select(sd, spec.pdf * p[1], pdf)
    flags = dr.select(sd, spec.flags, flags)
    dd = b_diel & diel_delta
    f = dr.select(dd, diel.f * m.transmission * dr.select(diel.wi.z > 0.0, mi.Color3f(1.0), m.base_color), f)
    pdf = dr.select(dd, diel.pdf * p[2], pdf)
    flags = dr.select(dd, diel.flags, flags)

    valid &= pdf > 0.0
    return Sample(wi, dr.select(valid, f, mi.Color3f(0.0)), dr.select(valid, pdf, 0.0), flags, valid)


def material_is_delta(m):
    return (m.alpha < DELTA_ALPHA) & (dr.max(m.diffuse) <= 0.0) & (dr.max(m.diffuse_transmission) <= 0.0)


# ------------------------------------------------------------------------------------------
# Textures (textures.wgsl)

ADDRESS_CLAMP = 0
ADDRESS_REPEAT = 1
ADDRESS_MIRROR = 2


def srgb_to_linear_np(c):
    c = np.asarray(c, dtype=np.float32)
    low = c / np.float32(12.92)
    high = ((c + np.float32(0.055)) / np.float32(1.055)) ** np.float32(2.4)
    return np.where(c <= 0.04045, low, high).astype(np.float32)


class Texture:
    """An RGBA texture decoded to linear f32 texels (sRGB decoded per texel, before filtering).

    `texels` is (height, width, 4) in [0, 1]; row 0 is the top of the image, and uv (0, 0) its
    top-left corner, as in glTF, Bevy and the tracer.
    """

    def __init__(self, texels, address_u=ADDRESS_REPEAT, address_v=ADDRESS_REPEAT, nearest=False):
        texels = np.ascontiguousarray(texels, dtype=np.float32)
        self.height, self.width = texels.shape[0], texels.shape[1]
        self.data = float_array(texels.ravel())
        self.address_u = address_u
        self.address_v = address_v
        self.nearest = nearest

    @staticmethod
    def _address(i, n, mode):
        if mode == ADDRESS_REPEAT:
            return ((i % n) + n) % n
        if mode == ADDRESS_MIRROR:
            period = 2 * n
            k = ((i % period) + period) % period
            return dr.select(k < n, k, period - 1 - k)
        return dr.clip(i, 0, n - 1)

    def _load(self, x, y, active):
        xi = self._address(x, self.width, self.address_u)
        yi = self._address(y, self.height, self.address_v)
        idx = mi.UInt32(yi * self.width + xi) * 4
        return [gather_float(self.data, idx + c, active) for c in range(4)]

    def eval(self, uv, active=True):
        finite = dr.isfinite(uv.x) & dr.isfinite(uv.y)
        u = dr.select(finite, uv.x, 0.0)
        v = dr.select(finite, uv.y, 0.0)
        px = dr.clip(u * self.width, -1.0e7, 1.0e7)
        py = dr.clip(v * self.height, -1.0e7, 1.0e7)
        if self.nearest:
            return self._load(mi.Int32(dr.floor(px)), mi.Int32(dr.floor(py)), active)
        qx = px - 0.5
        qy = py - 0.5
        bx = dr.floor(qx)
        by = dr.floor(qy)
        fx = qx - bx
        fy = qy - by
        ix = mi.Int32(bx)
        iy = mi.Int32(by)
        c00 = self._load(ix, iy, active)
        c10 = self._load(ix + 1, iy, active)
        c01 = self._load(ix, iy + 1, active)
        c11 = self._load(ix + 1, iy + 1, active)
        return [dr.lerp(dr.lerp(c00[c], c10[c], fx), dr.lerp(c01[c], c11[c], fx), fy) for c in range(4)]


# ------------------------------------------------------------------------------------------
# The Mitsuba plugin


class MaterialParams:
    """A StandardMaterial after `extract_material` (src/scene/material.rs): clamped factors."""

    def __init__(self):
        self.name = ""
        self.base_color = [1.0, 1.0, 1.0, 1.0]  # linear, clamped to [0, 1]
        self.base_color_texture = None
        self.emissive = [0.0, 0.0, 0.0]  # nits, >= 0
        self.emissive_texture = None
        self.perceptual_roughness = 0.5
        self.metallic = 0.0
        self.metallic_roughness_texture = None
        self.f0_dielectric = [0.04, 0.04, 0.04]  # 0.16 (reflectance * specular_tint)^2
        self.specular_transmission = 0.0
        self.diffuse_transmission = 0.0
        self.ior = 1.5
        self.thickness = 0.0
        self.absorption = [0.0, 0.0, 0.0]  # per scene unit
        self.unlit = False
        self.alpha_mode = "opaque"  # opaque | mask | blend
        self.alpha_cutoff = 0.5
        self.cull = 0  # 0 none, 1 back, 2 front
        self.uv_transform = (1.0, 0.0, 0.0, 1.0)  # columns x_axis.xy, y_axis.xy
        self.uv_offset = (0.0, 0.0)
        self.exposure = 1.0  # the camera's exposure, for unlit surfaces
        self.normal_map_texture = None  # linear rgb; needs tangents on the mesh
        self.flip_normal_map_y = False
        self.has_tangents = False  # every mesh with this material carries the tangent attributes


class ShadingFrame:
    """The tracer's shading frame at a hit, built from Mitsuba's interaction (surface.wgsl).

    With a normal map (`params.normal_map_texture`) on a mesh that carries tangents (the mesh
    attributes `vertex_tangent`, world-space per-vertex tangents, and `face_tangent_sign`, the
    bitangent sign of each face's first vertex, which is the one the tracer reads), the
    interpolated normal is replaced as surface.wgsl does: Gram-Schmidt of the interpolated tangent
    against the interpolated normal, B = sign N x T, N' = normalize(x T + y B + z N) from the
    texel (2 rgb - 1), before the normal is turned to the viewer's side."""

    def __init__(self, si, params=None, uv=None, active=True):
        wo_w = si.to_world(si.wi)  # towards the viewer
        ng_front = si.n  # Mitsuba's n: the winding normal, normalize(cross(p1 - p0, p2 - p0))
        self.front = dr.dot(ng_front, wo_w) > 0.0
        ng = dr.select(self.front, ng_front, -ng_front)
        ns = si.sh_frame.n  # interpolated vertex normal (the face normal without vertex normals)
        ns = dr.select(dr.dot(ns, ng_front) < 0.0, -ns, ns)
        if params is not None and params.normal_map_texture is not None and params.has_tangents:
            t = mi.Vector3f(si.shape.eval_attribute_3("vertex_tangent", si, active))
            sign = si.shape.eval_attribute_1("face_tangent_sign", si, active)
            t = t - ns * dr.dot(ns, t)
            t_len2 = dr.dot(t, t)
            ok = t_len2 > 1e-12
            t = t * dr.rsqrt(dr.select(ok, t_len2, 1.0))
            b = dr.select(sign < 0.0, -1.0, 1.0) * dr.cross(ns, t)
            texel = params.normal_map_texture.eval(uv, active)
            nx, ny, nz = texel[0] * 2.0 - 1.0, texel[1] * 2.0 - 1.0, texel[2] * 2.0 - 1.0
            if params.flip_normal_map_y:
                ny = -ny
            mapped = t * nx + b * ny + ns * nz
            m_len2 = dr.dot(mapped, mapped)
            use = ok & (m_len2 > 1e-12)
            ns = dr.select(use, mapped * dr.rsqrt(dr.select(use, m_len2, 1.0)), ns)
        ns = dr.select(self.front, ns, -ns)
        bad = (dr.dot(ns, ng) <= 0.0) | (dr.dot(ns, wo_w) <= 1e-4)
        ns = dr.select(bad, ng, ns)
        self.ng = ng
        self.frame = mi.Frame3f(ns)
        self.wo = self.frame.to_local(wo_w)


class BevyStandardBSDF(mi.BSDF):
    """bevy_path_tracer's StandardMaterial (docs/MATERIALS.md)."""

    def __init__(self, props=None):
        mi.BSDF.__init__(self, props if props is not None else mi.Properties("bevy_standard"))
        self.params = MaterialParams()
        if props is not None:
            p = self.params
            if props.has_property("base_color"):
                p.base_color = list(props["base_color"]) + [1.0]
            for key in ("perceptual_roughness", "metallic", "specular_transmission",
                        "diffuse_transmission", "ior", "thickness"):
                if props.has_property(key):
                    setattr(p, key, float(props[key]))
            if props.has_property("reflectance"):
                r = float(props["reflectance"])
                p.f0_dielectric = [0.16 * r * r] * 3
        self.configure(self.params)

    def configure(self, params):
        self.params = params
        flags = (mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.GlossyReflection
                 | mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide)
        if params.specular_transmission > 0.0 or params.diffuse_transmission > 0.0:
            flags |= mi.BSDFFlags.GlossyTransmission | mi.BSDFFlags.DeltaTransmission
            flags |= mi.BSDFFlags.DiffuseTransmission
        if params.perceptual_roughness ** 2 < DELTA_ALPHA or params.metallic_roughness_texture is not None:
            flags |= mi.BSDFFlags.DeltaReflection
        self.m_flags = flags
        self.m_components = [flags]

    # -- material at a hit ---------------------------------------------------------------

    def _uv(self, si):
        a, b, c, d = self.params.uv_transform
        ox, oy = self.params.uv_offset
        return mi.Point2f(a * si.uv.x + c * si.uv.y + ox, b * si.uv.x + d * si.uv.y + oy)

    def _base(self, si, active):
        p = self.params
        base = [mi.Float(v) for v in p.base_color]
        if p.base_color_texture is not None:
            t = p.base_color_texture.eval(self._uv(si), active)
            base = [base[i] * t[i] for i in range(4)]
        return base

    def _material(self, si, front, active):
        p = self.params
        base = self._base(si, active)
        base_rgb = mi.Color3f(base[0], base[1], base[2])
        roughness = mi.Float(p.perceptual_roughness)
        metallic = mi.Float(p.metallic)
        if p.metallic_roughness_texture is not None:
            t = p.metallic_roughness_texture.eval(self._uv(si), active)
            roughness = saturate(roughness * t[1])
            metallic = saturate(metallic * t[2])
        st = p.specular_transmission
        diffuse_base = base_rgb * (1.0 - metallic) * (1.0 - st)
        f0 = mi.Color3f(*p.f0_dielectric)
        thin = mi.Bool(p.thickness <= 0.0)
        ior = p.ior
        eta = dr.select(thin, ior, dr.select(front, ior, 1.0 / ior))
        return ShadingMaterial(
            base_color=base_rgb,
            alpha=roughness * roughness,
            diffuse=diffuse_base * (1.0 - p.diffuse_transmission),
            perceptual_roughness=roughness,
            normal_reflectance=dr.lerp(f0, base_rgb, metallic),
            transmission=st * (1.0 - metallic),
            diffuse_transmission=diffuse_base * p.diffuse_transmission,
            eta=mi.Float(eta),
            thin=thin,
        )

    # -- Mitsuba's interface -------------------------------------------------------------

    def _eval_pdf(self, si, wo_mi, active):
        sf = ShadingFrame(si, self.params, self._uv(si), active)
        m = self._material(si, sf.front, active)
        lobes = material_lobes(m, sf.wo)
        wi_w = si.to_world(wo_mi)
        wi = sf.frame.to_local(wi_w)
        f = material_eval_lobes(m, lobes, sf.wo, wi)
        pdf = material_pdf_lobes(m, lobes, sf.wo, wi)
        # A direction on the other side of the real surface than the shading frame says gets
        # nothing (path_trace.wgsl's direct_light), which also keeps shading normals from leaking.
        side_ok = dr.dot(wi_w, sf.ng) * wi.z > 0.0
        value = dr.select(active & side_ok, f * dr.abs(wi.z), mi.Color3f(0.0))
        return value, dr.select(active, pdf, 0.0)

    def eval(self, ctx, si, wo, active=True):
        return self._eval_pdf(si, wo, active)[0]

    def pdf(self, ctx, si, wo, active=True):
        return self._eval_pdf(si, wo, active)[1]

    def eval_pdf(self, ctx, si, wo, active=True):
        return self._eval_pdf(si, wo, active)

    def sample(self, ctx, si, sample1, sample2, active=True):
        sf = ShadingFrame(si, self.params, self._uv(si), active)
        m = self._material(si, sf.front, active)
        lobes = material_lobes(m, sf.wo)
        s = material_sample_lobes(m, lobes, sf.wo, mi.Vector3f(sample2.x, sample2.y, sample1))
        wi_w = sf.frame.to_world(s.wi)
        ok = active & s.valid & (dr.dot(wi_w, sf.ng) * s.wi.z > 0.0)
        bs = dr.zeros(mi.BSDFSample3f)
        bs.wo = si.to_local(wi_w)
        bs.pdf = dr.select(ok, s.pdf, 0.0)
        delta = (s.flags & FLAG_DELTA) != 0
        transmitted = (s.flags & FLAG_TRANSMISSION) != 0
        bs.sampled_type = dr.select(
            delta,
            dr.select(transmitted, mi.UInt32(+mi.BSDFFlags.DeltaTransmission),
                      mi.UInt32(+mi.BSDFFlags.DeltaReflection)),
            dr.select(transmitted, mi.UInt32(+mi.BSDFFlags.GlossyTransmission),
                      mi.UInt32(+mi.BSDFFlags.GlossyReflection)))
        bs.sampled_component = mi.UInt32(0)
        bs.eta = dr.select(transmitted & NOT(m.thin), m.eta, 1.0)
        weight = s.f * dr.abs(s.wi.z) / dr.select(s.pdf > 0.0, s.pdf, 1.0)
        return bs, dr.select(ok, weight, mi.Color3f(0.0))

    # Per-hit attributes the integrator reads (`reference_integrator.py`).
    def eval_attribute_3(self, name, si, active=True):
        p = self.params
        if name == "emission":
            e = mi.Color3f(*p.emissive)
            if p.unlit or max(p.emissive) <= 0.0:
                return mi.Color3f(0.0)
            if p.emissive_texture is not None:
                t = p.emissive_texture.eval(self._uv(si), active)
                e = e * mi.Color3f(t[0], t[1], t[2])
            return e
        if name == "unlit_radiance":
            if not p.unlit:
                return mi.Color3f(0.0)
            b = self._base(si, active)
            return mi.Color3f(b[0], b[1], b[2]) / p.exposure
        if name == "absorption":
            return mi.Color3f(*p.absorption) if p.thickness > 0.0 else mi.Color3f(0.0)
        return mi.Color3f(0.0)

    def eval_attribute_1(self, name, si, active=True):
        p = self.params
        if name == "opacity":
            if p.alpha_mode == "opaque":
                return mi.Float(1.0)
            a = self._base(si, active)[3]
            if p.alpha_mode == "mask":
                return dr.select(a >= p.alpha_cutoff, 1.0, 0.0)
            return a
        if name == "cull":
            return mi.Float(p.cull)
        if name == "unlit":
            return mi.Float(1.0 if p.unlit else 0.0)
        if name == "thin":
            return mi.Float(1.0 if p.thickness <= 0.0 else 0.0)
        if name == "emissive_luminance":
            return mi.Float(0.0 if p.unlit else luminance(p.emissive))
        if name == "is_delta":
            if p.unlit:
                return mi.Float(1.0)
            sf = ShadingFrame(si, self.params, self._uv(si), active)
            m = self._material(si, sf.front, active)
            return dr.select(material_is_delta(m), 1.0, 0.0)
        return mi.Float(0.0)

    def traverse(self, callback):
        pass

    def parameters_changed(self, keys):
        pass

    def to_string(self):
        p = self.params
        return (f"BevyStandardBSDF[name={p.name!r}, base_color={p.base_color}, "
                f"roughness={p.perceptual_roughness}, metallic={p.metallic}, "
                f"emissive={p.emissive}, transmission={p.specular_transmission}, ior={p.ior}]")


def register():
    mi.register_bsdf("bevy_standard", lambda props: BevyStandardBSDF(props))
