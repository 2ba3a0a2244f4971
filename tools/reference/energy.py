"""The specular-albedo table E(mu, alpha) of `src/scene/energy.rs`, ported to numpy.

E(mu, alpha) is the directional albedo of single-scattering GGX with F = 1 (GGX D,
height-correlated Smith G2). Sampling visible normals (spherical caps, k = 1, as
`ggx_sample_visible_normal`) turns the integral into the mean of G2 / G1(wo), taken with a
64 x 64 stratified midpoint rule, exactly as `directional_albedo` in energy.rs. The table is
32 x 32 on a closed grid: entry [j, i] (row = roughness index j, column = mu index i) is
E(max(i / 31, 1e-3), (j / 31)^2), stored as f32, read bilinearly by `lookup` exactly as
`ggx_directional_albedo` in bsdf.wgsl reads the texture.
"""

import math

import numpy as np

SIZE = 32
STRATA = 64


def _ggx_t(alpha, x, y, z):
    return np.sqrt(alpha * alpha * (x * x + y * y) + z * z)


def directional_albedo(mu, alpha, strata=STRATA):
    """E(mu, alpha) by energy.rs's stratified visible-normal quadrature (float64)."""
    mu = min(max(float(mu), 1e-6), 1.0)
    alpha = float(alpha)
    wo = np.array([math.sqrt(max(1.0 - mu * mu, 0.0)), 0.0, mu])
    g1_o = 2.0 * mu / (mu + _ggx_t(alpha, wo[0], wo[1], wo[2]))
    a, b = np.meshgrid(np.arange(strata), np.arange(strata), indexing="ij")
    u0 = (a.ravel() + 0.5) / strata
    u1 = (b.ravel() + 0.5) / strata
    # sample_visible_normal (energy.rs), k = 1.
    i = np.array([wo[0] * alpha, wo[1] * alpha, wo[2]])
    i = i / np.linalg.norm(i)
    phi = 2.0 * math.pi * u0
    z = (1.0 - u1) * (1.0 + i[2]) - i[2]
    sin_theta = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    mx = i[0] + sin_theta * np.cos(phi)
    my = i[1] + sin_theta * np.sin(phi)
    mz = i[2] + z
    hx, hy, hz = mx * alpha, my * alpha, mz
    ln = np.sqrt(hx * hx + hy * hy + hz * hz)
    ok = ln > 0.0  # glam's try_normalize fails only for zero/non-finite length
    hx = np.where(ok, hx / np.where(ok, ln, 1.0), 0.0)
    hy = np.where(ok, hy / np.where(ok, ln, 1.0), 0.0)
    hz = np.where(ok, hz / np.where(ok, ln, 1.0), 1.0)
    d = wo[0] * hx + wo[1] * hy + wo[2] * hz
    wix = 2.0 * d * hx - wo[0]
    wiy = 2.0 * d * hy - wo[1]
    wiz = 2.0 * d * hz - wo[2]
    keep = wiz > 0.0
    wiz_k = np.where(keep, wiz, 1.0)
    g2 = 2.0 * mu * wiz_k / (wiz_k * _ggx_t(alpha, wo[0], wo[1], wo[2])
                             + mu * _ggx_t(alpha, wix, wiy, wiz_k))
    return float(np.sum(np.where(keep, g2 / g1_o, 0.0)) / (strata * strata))


def brute_force(mu, alpha, n=600):
    """energy.rs's test quadrature over the hemisphere of wi, without importance sampling."""
    wo = np.array([math.sqrt(1.0 - mu * mu), 0.0, mu])
    ct = (np.arange(n) + 0.5) / n
    phi = 2.0 * math.pi * (np.arange(n) + 0.5) / n
    ct, phi = np.meshgrid(ct, phi, indexing="ij")
    st = np.sqrt(1.0 - ct * ct)
    wi = np.stack([st * np.cos(phi), st * np.sin(phi), ct])
    h = wo[:, None, None] + wi
    h = h / np.linalg.norm(h, axis=0)
    a2 = alpha * alpha
    s = h[0] ** 2 + h[1] ** 2 + a2 * h[2] ** 2
    d = a2 / (math.pi * s * s)
    g2 = 2.0 * mu * ct / (ct * _ggx_t(alpha, *wo) + mu * _ggx_t(alpha, wi[0], wi[1], wi[2]))
    return float(np.sum(d * g2 / (4.0 * mu)) * 2.0 * math.pi / (n * n))


_TABLE = None


def table():
    """The 32 x 32 f32 table, [roughness index, mu index], as `specular_albedo_table`."""
    global _TABLE
    if _TABLE is None:
        t = np.zeros((SIZE, SIZE), dtype=np.float32)
        for j in range(SIZE):
            r = j / (SIZE - 1)
            for i in range(SIZE):
                mu = max(i / (SIZE - 1), 1e-3)
                t[j, i] = np.float32(directional_albedo(mu, r * r))
        _TABLE = t
    return _TABLE


def lookup(mu, perceptual_roughness):
    """`ggx_directional_albedo` of bsdf.wgsl in numpy (f32 arithmetic), vectorised."""
    t = table()
    last = np.float32(SIZE - 1)
    px = np.clip(np.asarray(mu, dtype=np.float32), 0, 1) * last
    py = np.clip(np.asarray(perceptual_roughness, dtype=np.float32), 0, 1) * last
    x0 = np.floor(px).astype(np.int64)
    y0 = np.floor(py).astype(np.int64)
    x1 = np.minimum(x0 + 1, SIZE - 1)
    y1 = np.minimum(y0 + 1, SIZE - 1)
    fx = (px - np.floor(px)).astype(np.float32)
    fy = (py - np.floor(py)).astype(np.float32)
    e00, e10 = t[y0, x0], t[y0, x1]
    e01, e11 = t[y1, x0], t[y1, x1]
    a = e00 + (e10 - e00) * fx
    b = e01 + (e11 - e01) * fx
    return a + (b - a) * fy


if __name__ == "__main__":
    e = directional_albedo(1.0, 1.0)
    print(f"E(1, 1) = {e:.6f}, 1 - ln 2 = {1 - math.log(2):.6f}, diff {e - (1 - math.log(2)):.2e}")
    for mu, alpha in [(0.9, 0.5), (0.5, 0.8), (0.3, 0.3), (0.1, 1.0)]:
        a, b = directional_albedo(mu, alpha), brute_force(mu, alpha)
        print(f"E({mu}, {alpha}) = {a:.5f}, brute force {b:.5f}, diff {a - b:.1e}")
    t = table()
    print("table min/max", t.min(), t.max(), "smoothest row at mu=1:", t[0, -1])
