"""A direct numpy (float64) transcription of `src/shaders/bsdf.wgsl`'s StandardMaterial eval and
pdf, independent of the Dr.Jit code in bevy_bsdf.py, for check_bsdf.py. Arrays are (N,) or
(N, 3); the local frame has +z along the shading normal on the viewer's side.
"""

import numpy as np

import energy

PI = np.pi
DELTA_ALPHA = 1e-3


def dot(a, b):
    return np.sum(a * b, axis=-1)


def lum(c):
    return c[..., 0] * 0.2126 + c[..., 1] * 0.7152 + c[..., 2] * 0.0722


def sat(x):
    return np.clip(x, 0.0, 1.0)


def normalize(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def schlick_weight(c):
    return sat(1.0 - c) ** 5


def fresnel_schlick(f0, c):
    f90 = sat(np.sum(f0, axis=-1) * (50.0 * 0.33))
    return f0 + (f90[..., None] - f0) * schlick_weight(c)[..., None]


def fresnel_dielectric(cos_i, eta):
    c = sat(cos_i)
    sin2_t = (1.0 - c * c) / (eta * eta)
    cos_t = np.sqrt(np.maximum(1.0 - sin2_t, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        rp = (eta * c - cos_t) / (eta * c + cos_t)
        rs = (c - eta * cos_t) / (c + eta * cos_t)
    return np.where(sin2_t >= 1.0, 1.0, 0.5 * (rp * rp + rs * rs))


def thin_slab(r):
    return 2.0 * r / (1.0 + r)


def ggx_d(a, h):
    a2 = a * a
    s = h[..., 0] ** 2 + h[..., 1] ** 2 + a2 * h[..., 2] ** 2
    return a2 / (PI * s * s)


def ggx_t(a, w):
    return np.sqrt(a * a * (w[..., 0] ** 2 + w[..., 1] ** 2) + w[..., 2] ** 2)


def ggx_g2(a, wo, wi):
    mo, mi = np.abs(wo[..., 2]), np.abs(wi[..., 2])
    den = mi * ggx_t(a, wo) + mo * ggx_t(a, wi)
    return np.where(den > 0, 2 * mo * mi / np.where(den > 0, den, 1.0), 0.0)


def bounded_k(a, wo):
    a = np.minimum(a, 1.0)
    a2 = a * a
    s = 1.0 + np.sqrt(wo[..., 0] ** 2 + wo[..., 1] ** 2)
    return (1 - a2) * s * s / (s * s + a2 * wo[..., 2] ** 2)


def pdf_k(a, wo, h, k):
    return ggx_d(a, h) / (2.0 * (k * wo[..., 2] + ggx_t(a, wo)))


def vn_pdf(a, wo, h):
    return 2.0 * np.maximum(dot(wo, h), 0.0) * ggx_d(a, h) / (wo[..., 2] + ggx_t(a, wo))


def ggx_eval(a, f0, wo, wi):
    ok = (wo[..., 2] > 0) & (wi[..., 2] > 0) & (a >= DELTA_ALPHA)
    h = normalize(wo + wi)
    v = fresnel_schlick(f0, dot(wo, h)) * (ggx_d(a, h) * ggx_g2(a, wo, wi) / (4 * wo[..., 2] * wi[..., 2]))[..., None]
    return np.where(ok[..., None], v, 0.0)


def ggx_pdf(a, wo, wi):
    ok = (wo[..., 2] > 0) & (wi[..., 2] > 0) & (a >= DELTA_ALPHA)
    h = normalize(wo + wi)
    return np.where(ok, pdf_k(a, wo, h, bounded_k(a, wo)), 0.0)


def compensation(f0, mu, pr):
    e = np.maximum(energy.lookup(mu, pr).astype(np.float64), 1e-3)
    return 1.0 + f0 * (1.0 / e - 1.0)[..., None]


def half_vector(wo, wi, eta):
    refl = wi[..., 2] > 0
    h = np.where(refl[..., None], wo + wi, wo + wi * eta[..., None])
    l2 = dot(h, h)
    ok = l2 > 1e-20
    h = h / np.sqrt(np.where(ok, l2, 1.0))[..., None]
    h = np.where((h[..., 2] < 0)[..., None], -h, h)
    bad = (dot(wo, h) <= 0) | (refl & (dot(wi, h) <= 0)) | (~refl & (dot(wi, h) >= 0))
    return np.where((ok & ~bad)[..., None], h, 0.0)


def diel_eval(a, eta, wo, wi):
    ok = (wo[..., 2] > 0) & (wi[..., 2] != 0) & (a >= DELTA_ALPHA) & (eta != 1.0)
    h = half_vector(wo, wi, eta)
    ok &= h[..., 2] > 0
    f = fresnel_dielectric(dot(wo, h), eta)
    dg = ggx_d(a, h) * ggx_g2(a, wo, wi)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = f * dg / (4 * wo[..., 2] * wi[..., 2])
        den = dot(wi, h) + dot(wo, h) / eta
        t = (1 - f) * dg * np.abs(dot(wi, h) * dot(wo, h) / (wo[..., 2] * wi[..., 2] * den * den)) / (eta * eta)
    return np.where(ok, np.where(wi[..., 2] > 0, r, t), 0.0)


def diel_pdf(a, eta, wo, wi):
    ok = (wo[..., 2] > 0) & (wi[..., 2] != 0) & (a >= DELTA_ALPHA) & (eta != 1.0)
    h = half_vector(wo, wi, eta)
    ok &= h[..., 2] > 0
    f = fresnel_dielectric(dot(wo, h), eta)
    ph = vn_pdf(a, wo, h)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = f * ph / (4 * dot(wo, h))
        den = dot(wi, h) + dot(wo, h) / eta
        t = (1 - f) * ph * np.abs(dot(wi, h)) / (den * den)
    return np.where(ok, np.where(wi[..., 2] > 0, r, t), 0.0)


def thin_eval(a, ior, wo, wi):
    ok = (wo[..., 2] > 0) & (wi[..., 2] != 0) & (a >= DELTA_ALPHA)
    wr = wi.copy()
    wr[..., 2] = np.abs(wr[..., 2])
    h = normalize(wo + wr)
    r = thin_slab(fresnel_dielectric(dot(wo, h), ior))
    lobe = ggx_d(a, h) * ggx_g2(a, wo, wr) / (4 * wo[..., 2] * wr[..., 2])
    return np.where(ok, lobe * np.where(wi[..., 2] > 0, r, 1 - r), 0.0)


def thin_pdf(a, ior, wo, wi):
    ok = (wo[..., 2] > 0) & (wi[..., 2] != 0) & (a >= DELTA_ALPHA)
    wr = wi.copy()
    wr[..., 2] = np.abs(wr[..., 2])
    h = normalize(wo + wr)
    r = thin_slab(fresnel_dielectric(dot(wo, h), ior))
    return np.where(ok, pdf_k(a, wo, h, bounded_k(a, wo)) * np.where(wi[..., 2] > 0, r, 1 - r), 0.0)


def shading_material(base, metallic, roughness, f0_dielectric, st, dt, ior, thin, front):
    """resolve_surface's ShadingMaterial (textures already applied). Returns a dict."""
    db = base * ((1 - metallic) * (1 - st))[..., None]
    return dict(
        base=base,
        pr=roughness,
        alpha=roughness * roughness,
        diffuse=db * (1 - dt)[..., None],
        dtrans=db * dt[..., None],
        nr=f0_dielectric + (base - f0_dielectric) * metallic[..., None],
        t=st * (1 - metallic),
        thin=thin,
        eta=np.where(thin, ior, np.where(front, ior, 1.0 / ior)),
    )


def lobes(m, wo):
    spec = (1 - m["t"]) * lum(fresnel_schlick(m["nr"], wo[..., 2]))
    f = fresnel_dielectric(wo[..., 2], m["eta"])
    f = np.where(m["thin"], thin_slab(f), f)
    diel = np.where(m["t"] > 0, m["t"] * (f + (1 - f) * np.maximum(lum(m["base"]), 0.05)), 0.0)
    w = np.stack([lum(m["diffuse"]), spec, diel, lum(m["dtrans"])], axis=-1)
    total = w.sum(axis=-1)
    p = np.where((total > 0)[..., None], w / np.where(total > 0, total, 1.0)[..., None], 0.0)
    comp = (1 - m["t"])[..., None] * compensation(m["nr"], wo[..., 2], m["pr"])
    scale = np.where((m["alpha"] >= DELTA_ALPHA)[..., None], comp, (1 - m["t"])[..., None] * np.ones(3))
    scale = np.where((spec > 0)[..., None], scale, 0.0)
    return p, scale


def material_eval(m, wo, wi):
    p, scale = lobes(m, wo)
    ok = (wo[..., 2] > 0) & (wi[..., 2] != 0)
    refl = m["diffuse"] / PI + np.where((p[..., 1] > 0)[..., None], scale * ggx_eval(m["alpha"], m["nr"], wo, wi), 0.0)
    f = np.where((wi[..., 2] > 0)[..., None], refl, m["dtrans"] / PI)
    d = np.where(m["thin"], thin_eval(m["alpha"], m["eta"], wo, wi), diel_eval(m["alpha"], m["eta"], wo, wi))
    dl = m["t"][..., None] * d[..., None] * np.where((wi[..., 2] > 0)[..., None], 1.0, m["base"])
    f = f + np.where((p[..., 2] > 0)[..., None], dl, 0.0)
    return np.where(ok[..., None], f, 0.0)


def material_pdf(m, wo, wi):
    p, _ = lobes(m, wo)
    ok = (wo[..., 2] > 0) & (wi[..., 2] != 0)
    refl = p[..., 0] * np.maximum(wi[..., 2], 0) / PI + np.where(p[..., 1] > 0, p[..., 1] * ggx_pdf(m["alpha"], wo, wi), 0.0)
    pdf = np.where(wi[..., 2] > 0, refl, p[..., 3] * np.maximum(-wi[..., 2], 0) / PI)
    d = np.where(m["thin"], thin_pdf(m["alpha"], m["eta"], wo, wi), diel_pdf(m["alpha"], m["eta"], wo, wi))
    pdf = pdf + np.where(p[..., 2] > 0, p[..., 2] * d, 0.0)
    return np.where(ok, pdf, 0.0)
