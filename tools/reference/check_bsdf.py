#!/usr/bin/env python3
"""Self-checks of the reference BSDF (bevy_bsdf.py), run with the Mitsuba venv:

    python tools/reference/check_bsdf.py [--variant llvm_ad_rgb]

1. The E(mu, alpha) table: E(1, 1) = 1 - ln 2 and brute-force quadrature (energy.rs's tests).
2. eval and pdf of the Dr.Jit BSDF, called through Mitsuba's BSDF interface, against the
   independent numpy transcription of bsdf.wgsl (bsdf_numpy.py), for random materials
   (metallic, rough, smooth, glass thick and thin, diffuse transmission) and random direction
   pairs on both faces.
3. The white-metal furnace: metallic = 1, base = 1 reflects 1 within 1 % at roughness 0.1, 0.5,
   1 and mu in {1, 0.7, 0.3, 0.1}, both by sampling (mean of the sample weights) and by
   integrating eval over the hemisphere; without the compensation it reproduces E(mu, alpha).
4. Sampling agrees with eval / pdf: for every material the mean sample weight equals the
   hemisphere integral of eval (with the 1/eta^2 radiance scaling undone for refraction, glass
   conserves energy up to the uncompensated dielectric's loss).
Exits non-zero if a check fails.
"""

import argparse
import math
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--variant", default="llvm_ad_rgb")
    args = ap.parse_args()
    if args.variant.startswith("llvm") and "DRJIT_LIBLLVM_PATH" not in os.environ:
        if os.path.exists("/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"):
            os.environ["DRJIT_LIBLLVM_PATH"] = "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"
    import numpy as np
    np.seterr(all="ignore")
    import drjit as dr
    import mitsuba as mi

    mi.set_variant(args.variant)
    import bevy_bsdf as bb
    import bsdf_numpy as bn
    import energy

    failures = []

    def check(name, ok, detail):
        print(f"{'ok  ' if ok else 'FAIL'} {name}: {detail}")
        if not ok:
            failures.append(name)

    # 1. the table ------------------------------------------------------------------------
    e11 = energy.directional_albedo(1.0, 1.0)
    check("E(1, 1) = 1 - ln 2", abs(e11 - (1 - math.log(2))) < 1e-4, f"{e11:.6f} vs {1 - math.log(2):.6f}")
    for mu, alpha in [(0.9, 0.5), (0.5, 0.8), (0.3, 0.3), (0.1, 1.0)]:
        a, b = energy.directional_albedo(mu, alpha), energy.brute_force(mu, alpha)
        check(f"E({mu}, {alpha}) vs brute force", abs(a - b) < 2e-3, f"{a:.5f} vs {b:.5f}")
    t = energy.table()
    check("table bounded, smooth row ~1", bool((t > 0).all() and (t <= 1 + 1e-5).all() and t[0, -1] > 0.999),
          f"min {t.min():.4f} max {t.max():.6f}")

    rng = np.random.default_rng(1)

    def make_bsdf(base, metallic, roughness, reflectance, st, dt, ior, thickness):
        p = bb.MaterialParams()
        p.base_color = [float(x) for x in base] + [1.0]
        p.metallic = float(metallic)
        p.perceptual_roughness = float(roughness)
        p.f0_dielectric = [0.16 * float(reflectance) ** 2] * 3
        p.specular_transmission = float(st)
        p.diffuse_transmission = float(dt)
        p.ior = float(ior)
        p.thickness = float(thickness)
        b = bb.BevyStandardBSDF()
        b.configure(p)
        return b

    def interaction(wo_np):
        n = len(wo_np)
        si = dr.zeros(mi.SurfaceInteraction3f, n)
        si.n = mi.Normal3f(0.0, 0.0, 1.0)
        si.sh_frame = mi.Frame3f(mi.Vector3f(1, 0, 0), mi.Vector3f(0, 1, 0), mi.Vector3f(0, 0, 1))
        si.wi = mi.Vector3f(*[wo_np[:, k].astype(np.float32) for k in range(3)])
        si.uv = mi.Point2f(0.0, 0.0)
        return si

    ctx = mi.BSDFContext()

    def sphere(n):
        v = rng.normal(size=(n, 3))
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    # 2. Dr.Jit vs numpy -------------------------------------------------------------------
    worst_f = worst_p = 0.0
    bad = 0
    total = 0
    cases = 0
    for case in range(240):
        kind = case % 8
        base = rng.uniform(0, 1, 3)
        metallic = [0.0, 1.0, rng.uniform()][case % 3]
        roughness = [rng.uniform(0.05, 1.0), 1.0, rng.uniform(0.0, 0.03), rng.uniform(0.2, 0.6)][case % 4]
        reflectance = [0.5, rng.uniform(), 0.0, 1.0][(case // 4) % 4]
        st = [0.0, 1.0, rng.uniform()][(case // 2) % 3] if kind in (2, 3, 4, 5) else 0.0
        dt = rng.uniform() if kind == 6 else 0.0
        ior = rng.uniform(1.05, 2.0)
        thickness = 0.0 if kind in (3, 5) else 1.0
        b = make_bsdf(base, metallic, roughness, reflectance, st, dt, ior, thickness)
        m_pairs = 512
        wo = sphere(m_pairs)
        wi = sphere(m_pairs)
        # Keep away from the grazing cut-off the wrapper applies (n.v <= 1e-4 uses ng, same here).
        keep = np.abs(wo[:, 2]) > 2e-3
        wo, wi = wo[keep], wi[keep]
        si = interaction(wo)
        wi_mi = mi.Vector3f(*[wi[:, k].astype(np.float32) for k in range(3)])
        f_dr, pdf_dr = b.eval_pdf(ctx, si, wi_mi)
        f_dr = np.array(f_dr).T if np.array(f_dr).shape[0] == 3 else np.array(f_dr)
        pdf_dr = np.array(pdf_dr)
        front = wo[:, 2] > 0
        s = np.where(front, 1.0, -1.0)[:, None]
        wo_l = wo * np.array([1, 1, 1]) * np.concatenate([np.ones((len(wo), 2)), s], axis=1)
        wi_l = wi * np.concatenate([np.ones((len(wi), 2)), s], axis=1)
        n = len(wo)
        mat = bn.shading_material(
            np.tile(base, (n, 1)), np.full(n, metallic), np.full(n, roughness),
            np.full((n, 3), 0.16 * reflectance ** 2), np.full(n, st), np.full(n, dt), np.full(n, ior),
            np.full(n, thickness <= 0.0), front)
        f_np = bn.material_eval(mat, wo_l, wi_l) * np.abs(wi_l[:, 2:3])
        pdf_np = bn.material_pdf(mat, wo_l, wi_l)
        # float32 against float64: relative error, with an absolute floor.
        ef = np.abs(f_dr - f_np) / (np.abs(f_np) + 1e-4)
        ep = np.abs(pdf_dr - pdf_np) / (np.abs(pdf_np) + 1e-4)
        # Sharp lobes (alpha < 0.01) near their peak lose f32 precision in the half vector.
        sharp = roughness * roughness < 0.01
        tol = 2e-2 if sharp else 2e-3
        bad_here = int(np.sum((ef.max(axis=1) > tol) | (ep > tol)))
        bad += bad_here
        total += n
        cases += 1
        if not sharp:
            worst_f = max(worst_f, float(ef.max()))
            worst_p = max(worst_p, float(ep.max()))
    check("Dr.Jit eval/pdf == numpy transcription", bad <= total * 1e-3,
          f"{cases} materials, {total} direction pairs, {bad} beyond tolerance; worst relative error "
          f"(non-sharp lobes) eval {worst_f:.2e}, pdf {worst_p:.2e}")

    # helpers for integrals ------------------------------------------------------------------
    def mean_weight(b, mu, n=1 << 20):
        wo = np.tile([math.sqrt(1 - mu * mu), 0.0, mu], (n, 1))
        si = interaction(wo)
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(7, n)
        bs, w = b.sample(ctx, si, sampler.next_1d(), sampler.next_2d())
        w = np.array(w, dtype=np.float64)
        w = w if w.shape[0] == 3 else w.T
        wo_z = np.array(bs.wo.z)
        refl = wo_z > 0
        return w, refl

    def hemisphere_integral(b, mu, n=1 << 22, upper_only=False):
        """Integral of eval (f cos) over the sphere by uniform sampling: (reflected, transmitted,
        integral of pdf) and the standard errors of the first two (green channel)."""
        d = sphere(n)
        if upper_only:
            d[:, 2] = np.abs(d[:, 2])
        wo = np.tile([math.sqrt(1 - mu * mu), 0.0, mu], (n, 1))
        si = interaction(wo)
        wi = mi.Vector3f(*[d[:, k].astype(np.float32) for k in range(3)])
        f, pdf = b.eval_pdf(ctx, si, wi)
        f = np.array(f, dtype=np.float64)
        f = f if f.shape[0] == 3 else f.T
        area = 2 * math.pi if upper_only else 4 * math.pi
        up = d[:, 2] > 0
        vr = np.where(up, f[1], 0.0) * area
        vt = np.where(~up, f[1], 0.0) * area
        fr = f[:, up].sum(axis=1) * area / n
        ft = f[:, ~up].sum(axis=1) * area / n
        pint = np.array(pdf).sum() * area / n
        return fr, ft, pint, vr.std() / math.sqrt(n), vt.std() / math.sqrt(n)

    # 3. white furnace -------------------------------------------------------------------
    for roughness in (0.1, 0.5, 1.0):
        b = make_bsdf([1, 1, 1], 1.0, roughness, 0.5, 0, 0, 1.5, 1.0)
        for mu in (1.0, 0.7, 0.3, 0.1):
            w, _ = mean_weight(b, mu)
            a_s = float(w.mean(axis=1)[1])
            fr, _, _, se, _ = hemisphere_integral(b, mu, upper_only=True)
            a_e = float(fr[1])
            check(f"white metal furnace r={roughness} mu={mu}",
                  abs(a_s - 1) < 0.01 and abs(a_e - 1) < 0.01 + 4 * se,
                  f"sampled {a_s:.4f}, eval integral {a_e:.4f} +- {se:.4f}")
        # Without the compensation: divide it out of the sample weights.
        for mu in (1.0, 0.3):
            w, _ = mean_weight(b, mu)
            e_tab = float(energy.lookup(mu, roughness))
            comp = 1.0 / max(e_tab, 1e-3)
            a = float(w.mean(axis=1)[1]) / comp
            e_true = energy.directional_albedo(mu, roughness ** 2)
            check(f"uncompensated albedo r={roughness} mu={mu}", abs(a - e_true) < 0.01,
                  f"{a:.4f} vs E = {e_true:.4f} (table {e_tab:.4f})")

    # 4. sampling vs eval for mixtures ---------------------------------------------------
    mats = [
        ("red plastic r=0.5", ([0.8, 0.1, 0.1], 0.0, 0.5, 0.5, 0, 0, 1.5, 1.0)),
        ("gold r=0.3", ([1.0, 0.78, 0.34], 1.0, 0.3, 0.5, 0, 0, 1.5, 1.0)),
        ("rough glass r=0.3 (solid)", ([1, 1, 1], 0.0, 0.3, 0.5, 1.0, 0, 1.5, 1.0)),
        ("rough thin glass r=0.4", ([0.9, 0.9, 1.0], 0.0, 0.4, 0.5, 1.0, 0, 1.5, 0.0)),
        ("half glass half plastic r=0.6", ([0.5, 0.7, 0.3], 0.0, 0.6, 0.5, 0.5, 0, 1.33, 1.0)),
        ("diffuse transmission", ([0.7, 0.7, 0.7], 0.0, 0.8, 0.5, 0, 0.5, 1.5, 1.0)),
    ]
    for name, params in mats:
        b = make_bsdf(*params)
        for mu in (0.9, 0.4):
            w, refl = mean_weight(b, mu)
            n_s = w.shape[1]
            ws_r = w[:, refl].sum(axis=1)[1] / n_s
            ws_t = w[:, ~refl].sum(axis=1)[1] / n_s
            se_sr = np.where(refl, w[1], 0.0).std() / math.sqrt(n_s)
            se_st = np.where(~refl, w[1], 0.0).std() / math.sqrt(n_s)
            fr, ft, pint, se_r, se_t = hemisphere_integral(b, mu)
            tol_r = 4 * math.hypot(se_r, se_sr) + 1e-3
            tol_t = 4 * math.hypot(se_t, se_st) + 1e-3
            ok = abs(ws_r - fr[1]) < tol_r and abs(ws_t - ft[1]) < tol_t
            eta = params[6]
            flux = fr[1] + ft[1] * (eta * eta if params[7] > 0 and params[4] > 0 else 1.0)
            check(f"sample == eval: {name} mu={mu}", ok and pint <= 1.03,
                  f"reflect {ws_r:.4f} vs {fr[1]:.4f} (+-{tol_r / 4:.4f}), transmit {ws_t:.4f} vs "
                  f"{ft[1]:.4f} (+-{tol_t / 4:.4f}), "
                  f"integral of pdf {pint:.4f}, flux albedo {flux:.4f}")

    if failures:
        print(f"{len(failures)} check(s) failed: {failures}")
        sys.exit(1)
    print("all checks passed")


if __name__ == "__main__":
    main()
