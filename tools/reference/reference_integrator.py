"""A unidirectional path tracer for Mitsuba 3 (a Python `mi.SamplingIntegrator`) with the light
transport conventions of bevy_path_tracer (src/shaders/path_trace.wgsl, lights.wgsl):

- `max_depth` has Mitsuba's meaning (1 = emitters seen directly), i.e. max_bounces + 1;
- emission is two-sided (emissive triangles radiate from both faces) and is found both by
  next-event estimation (triangles picked in proportion to luminance(emissive factor) x area)
  and by BSDF sampling, weighed by the power heuristic; unlit surfaces emit base colour /
  exposure, are not light-sampled and scatter nothing;
- punctual lights (point, spot, directional) are delta lights with Bevy's range window and
  spot cone falloff, found by light sampling only (the camera does not see them);
- a directional light with a sun disc (SunDisc, kept in the glTF light's extras) is a disc of
  uniform radiance E / (pi sin^2 a) within angular radius a of its direction, E its illuminance:
  light sampling picks a direction uniformly in that cone, and BSDF rays after the first bounce
  that escape within it collect its radiance, the two weighed by the power heuristic;
- a point or spot light with a radius r > 0 is a sphere light (lights.wgsl): seen from a point p
  outside it, the sphere has uniform radiance I * falloff(p) / (pi r^2), with the range window and
  cone factor of its centre seen from p; light sampling picks a direction uniformly in the cone
  it subtends, and BSDF rays after the first bounce that pass through it collect its radiance
  (it neither occludes nor is seen by the camera), the two weighed by the power heuristic. From
  inside the sphere it is a point light at its centre;
- rays that escape see the background radiance, or an equirectangular environment looked up
  at the nearest texel with the tracer's mapping (environment.wgsl: u = 1/2 + atan2(x, -z) / 2pi,
  v = acos(y) / pi); the environment is light-sampled as the tracer samples it (a texel with
  probability proportional to luminance x sin(theta of its row centre), uniform within it) and
  weighed against BSDF sampling by the power heuristic; after the first bounce Bevy's ambient
  light adds to either;
- alpha mask and blend let rays pass (blend with probability 1 - alpha; shadow rays take the
  expected transmittance), `cull_mode` applies to camera rays only;
- Beer-Lambert absorption along path segments inside solids (thickness > 0);
- no Russian roulette unless `rr_depth` is set.

It is not Mitsuba's `path` integrator, because `path` has one-sided area emitters, Mitsuba's
own point/spot falloffs, no camera-only culling and no ambient term; `reference.py --integrator
path` runs Mitsuba's `path` on the same scene as a cross-check where those do not matter.
"""

import math

import drjit as dr
import mitsuba as mi
import numpy as np

from bevy_bsdf import IS_JIT, NOT, float_array, gather_float


def power_heuristic(a, b):
    a2 = a * a
    b2 = b * b
    return dr.select(a2 > 0.0, a2 / dr.select(a2 > 0.0, a2 + b2, 1.0), 0.0)


def range_falloff(distance_squared, inverse_range_squared):
    if inverse_range_squared <= 0.0:
        return mi.Float(1.0)
    factor = distance_squared * inverse_range_squared
    smooth = dr.clip(1.0 - factor * factor, 0.0, 1.0)
    return smooth * smooth


class ReferenceIntegrator(mi.SamplingIntegrator):
    def __init__(self, props=None):
        mi.SamplingIntegrator.__init__(self, props if props is not None else mi.Properties())
        self.max_depth = 9
        self.rr_depth = 0  # 0: off
        self.background = [0.0, 0.0, 0.0]
        self.ambient = [0.0, 0.0, 0.0]
        self.lights = []
        self.n_emissive = 0
        self.one_sided_emission = False
        self.has_skips = False  # alpha or culling somewhere
        self.has_alpha = False
        self.has_absorption = False
        self.env_total = 0.0
        self.env_size = None

    def configure(self, max_depth, background, ambient, lights, emissive, has_alpha, has_cull,
                  has_absorption, rr_depth=0, one_sided_emission=False, environment=None,
                  env_light_sampling=True):
        """`emissive` = dict(p0, p1, p2, uv0, uv1, uv2: (n, 3/2) arrays, lum: (n,), bsdfs: list);
        `environment`: an (h, w, 3) float array of linear radiance, or None; with
        `env_light_sampling` off, only BSDF sampling finds it (a cross-check of the light
        sampling, unbiased but noisy)."""
        self.env_size = None
        self.env_total = 0.0
        if environment is not None:
            h, w, _ = environment.shape
            self.env_size = (w, h)
            flat = environment.reshape(-1, 3).astype(np.float64)
            self.env_rgb = [float_array(flat[:, k].astype(np.float32)) for k in range(3)]
            lum = flat @ np.array([0.2126, 0.7152, 0.0722])
            row_sin = np.repeat(np.sin(np.pi * (np.arange(h) + 0.5) / h), w)
            weight = np.maximum(lum, 0.0) * row_sin
            total = float(weight.sum())
            self.env_weight = float_array(weight.astype(np.float32))
            if total > 0.0 and env_light_sampling:
                self.env_total = total
                cdf = np.cumsum(weight) / total
                cdf[-1] = 1.0
                self.env_cdf_np = cdf.astype(np.float32)
                self.env_cdf = float_array(self.env_cdf_np)
        self.max_depth = int(max_depth)
        self.rr_depth = int(rr_depth)
        self.background = [float(v) for v in background]
        self.ambient = [float(v) for v in ambient]
        self.lights = lights
        self.has_alpha = has_alpha
        self.has_skips = has_alpha or has_cull
        self.has_absorption = has_absorption
        self.one_sided_emission = one_sided_emission
        self.n_emissive = 0
        if emissive is not None and len(emissive["lum"]) > 0:
            p0, p1, p2 = emissive["p0"], emissive["p1"], emissive["p2"]
            area = 0.5 * np.linalg.norm(np.cross(p1 - p0, p2 - p0), axis=1)
            w = emissive["lum"] * area
            keep = (w > 0) & np.isfinite(w)
            idx = np.nonzero(keep)[0]
            if len(idx) > 0:
                w = w[idx]
                self.total_power = float(np.sum(w))
                cdf = np.cumsum(w) / self.total_power
                cdf[-1] = 1.0
                self.cdf_np = cdf.astype(np.float32)
                self.cdf = float_array(self.cdf_np)
                # Per-component arrays: p0..p2 (3 floats), uv0..uv2 (2 floats) of each triangle.
                self.tri = {}
                for name, dim in (("p0", 3), ("p1", 3), ("p2", 3), ("uv0", 2), ("uv1", 2), ("uv2", 2)):
                    self.tri[name] = [float_array(emissive[name][idx, k]) for k in range(dim)]
                bsdf_list = [emissive["bsdfs"][i] for i in idx]
                self.tri_bsdf = mi.BSDFPtr(bsdf_list) if IS_JIT else bsdf_list
                self.n_emissive = len(idx)

    # -- rays ----------------------------------------------------------------------------

    def _skip(self, sampler, si, ray, camera, active):
        bsdf = si.bsdf(ray)
        opacity = bsdf.eval_attribute_1("opacity", si, active)
        cull = bsdf.eval_attribute_1("cull", si, active)
        front = dr.dot(si.n, ray.d) < 0.0
        culled = camera & (((cull == 1.0) & NOT(front)) | ((cull == 2.0) & front))
        u = sampler.next_1d(active)
        return active & (culled | (u >= opacity))

    @dr.syntax
    def intersect(self, scene, sampler, ray, camera, active):
        """The first hit that counts (alpha, camera culling) and its distance from ray.o."""
        si = scene.ray_intersect(ray, active)
        if dr.hint(self.has_skips, mode="scalar"):
            r = mi.Ray3f(ray)
            i = mi.UInt32(0)
            skip = self._skip(sampler, si, r, camera, active & si.is_valid())
            while skip & (i < 64):
                r = si.spawn_ray(r.d)
                si_next = scene.ray_intersect(r, skip)
                if dr.hint(IS_JIT, mode="scalar"):
                    si = dr.select(skip, si_next, si)
                else:
                    si = si_next
                i += 1
                skip = self._skip(sampler, si, r, camera, skip & si.is_valid())
            t = dr.norm(si.p - ray.o)
        else:
            t = mi.Float(si.t)
        return si, t

    @dr.syntax
    def visibility(self, scene, ray, active):
        """Transmittance of a shadow ray: 1 or 0, or the product of (1 - alpha) of blended hits."""
        if dr.hint(self.has_alpha, mode="scalar"):
            T = mi.Float(1.0)
            r = mi.Ray3f(ray)
            act = mi.Bool(active)
            i = mi.UInt32(0)
            while act & (i < 64):
                si = scene.ray_intersect(r, act)
                hit = act & si.is_valid()
                opacity = si.bsdf(r).eval_attribute_1("opacity", si, hit)
                T = dr.select(hit, T * (1.0 - opacity), T)
                remaining = r.maxt - si.t
                r2 = si.spawn_ray(r.d)
                r2.maxt = remaining
                r = r2
                act = hit & (T > 0.0)
                i += 1
            T = dr.select(active, T, 0.0)
        else:
            T = dr.select(active & NOT(scene.ray_test(ray, active)), 1.0, 0.0)
        return T

    # -- environment -----------------------------------------------------------------------

    def env_texel(self, d):
        """The texel index a world direction looks up, and sin(theta) of the direction."""
        w, h = self.env_size
        u = 0.5 + dr.atan2(d.x, -d.z) / (2.0 * math.pi)
        u = u - dr.floor(u)
        v = dr.acos(dr.clip(d.y, -1.0, 1.0)) / math.pi
        i = dr.minimum(mi.UInt32(u * w), w - 1)
        j = dr.minimum(mi.UInt32(v * h), h - 1)
        return j * w + i, dr.sqrt(dr.maximum(1.0 - d.y * d.y, 0.0))

    def env_radiance(self, idx, active):
        return mi.Color3f(*[gather_float(a, idx, active) for a in self.env_rgb])

    def env_pdf(self, idx, sin_theta, active):
        """Solid-angle density of `sample_env` at a direction in texel `idx`."""
        w, h = self.env_size
        p = gather_float(self.env_weight, idx, active) / self.env_total
        ok = active & (sin_theta > 0.0)
        return dr.select(ok, p * (w * h) / (2.0 * math.pi * math.pi * dr.select(ok, sin_theta, 1.0)), 0.0)

    def sample_env(self, scene, sampler, si, bsdf, ctx, active):
        w, h = self.env_size
        u = sampler.next_1d(active)
        u2 = sampler.next_2d(active)
        n = w * h
        if IS_JIT:
            idx = dr.binary_search(0, n - 1, lambda k: dr.gather(mi.Float, self.env_cdf, k) < u)
        else:
            idx = int(np.searchsorted(self.env_cdf_np, u, side="left"))
        idx = dr.minimum(mi.UInt32(idx), n - 1)
        i = idx % w
        j = idx // w
        phi = ((mi.Float(i) + u2.x) / w - 0.5) * (2.0 * math.pi)
        theta = (mi.Float(j) + u2.y) / h * math.pi
        direction = mi.Vector3f(dr.sin(theta) * dr.sin(phi), dr.cos(theta), -dr.sin(theta) * dr.cos(phi))
        pdf = self.env_pdf(idx, dr.sin(theta), active)
        ok = active & (pdf > 0.0)
        le = self.env_radiance(idx, ok)
        f, bsdf_pdf = bsdf.eval_pdf(ctx, si, si.to_local(direction), ok)
        ok &= dr.max(f * le) > 0.0
        vis = self.visibility(scene, si.spawn_ray(direction), ok)
        wgt = power_heuristic(pdf, bsdf_pdf)
        return dr.select(ok, f * le * (vis * wgt / dr.select(ok, pdf, 1.0)), 0.0)

    # -- next-event estimation -----------------------------------------------------------

    def sample_emissive(self, scene, sampler, si, bsdf, ctx, active):
        u = sampler.next_1d(active)
        u2 = sampler.next_2d(active)
        n = self.n_emissive
        if IS_JIT:
            idx = dr.binary_search(0, n - 1, lambda i: dr.gather(mi.Float, self.cdf, i) < u)
        else:
            idx = int(np.searchsorted(self.cdf_np, u, side="left"))
        idx = dr.minimum(idx, n - 1)
        g = lambda name, cls: cls(*[gather_float(a, idx, active) for a in self.tri[name]])
        p0, p1, p2 = g("p0", mi.Point3f), g("p1", mi.Point3f), g("p2", mi.Point3f)
        su = dr.sqrt(u2.x)
        b0 = 1.0 - su
        b1 = u2.y * su
        b2 = su - u2.y * su
        q = b0 * p0 + b1 * p1 + b2 * p2
        nrm = dr.cross(p1 - p0, p2 - p0)
        len_n = dr.norm(nrm)
        to_light = q - si.p
        dist2 = dr.squared_norm(to_light)
        dist = dr.sqrt(dist2)
        ok = active & (dist2 > 0.0) & (len_n > 0.0)
        direction = to_light / dr.select(ok, dist, 1.0)
        cos_l = dr.abs(dr.dot(nrm, direction)) / dr.select(ok, len_n, 1.0)
        ok &= cos_l > 0.0
        ebsdf = dr.gather(mi.BSDFPtr, self.tri_bsdf, idx, ok) if IS_JIT else self.tri_bsdf[idx]
        si_l = dr.zeros(mi.SurfaceInteraction3f)
        si_l.p = q
        si_l.t = mi.Float(0.0)
        uv0, uv1, uv2 = g("uv0", mi.Point2f), g("uv1", mi.Point2f), g("uv2", mi.Point2f)
        si_l.uv = b0 * uv0 + b1 * uv1 + b2 * uv2
        n_l = nrm / dr.select(ok, len_n, 1.0)
        si_l.n = n_l
        si_l.sh_frame = mi.Frame3f(n_l)
        si_l.wi = mi.Vector3f(0.0, 0.0, 1.0)
        lum = ebsdf.eval_attribute_1("emissive_luminance", si_l, ok)
        le = ebsdf.eval_attribute_3("emission", si_l, ok)
        if self.has_alpha:
            le = le * ebsdf.eval_attribute_1("opacity", si_l, ok)
        if self.one_sided_emission:
            le = dr.select(dr.dot(n_l, direction) < 0.0, le, 0.0)
        pdf = lum * dist2 / (self.total_power * cos_l)
        ok &= pdf > 0.0
        f, bsdf_pdf = bsdf.eval_pdf(ctx, si, si.to_local(direction), ok)
        ok &= dr.max(f * le) > 0.0
        vis = self.visibility(scene, si.spawn_ray_to(q), ok)
        w = power_heuristic(pdf, bsdf_pdf)
        return dr.select(ok, f * le * (vis * w / dr.select(ok, pdf, 1.0)), 0.0)

    def sample_sphere(self, scene, sampler, si, bsdf, ctx, light, active):
        """Next-event estimation of a sphere light from outside it (lights.wgsl
        sample_punctual_light): a direction uniform in the subtended cone, weighed against BSDF
        sampling by the power heuristic."""
        u = sampler.next_2d(active)
        pos = mi.Point3f(*[float(x) for x in light.position])
        r2 = float(light.radius) ** 2
        to_centre = pos - si.p
        d2 = dr.squared_norm(to_centre)
        ok = active & (d2 > r2)
        d = dr.sqrt(dr.select(ok, d2, 1.0))
        axis = to_centre / d
        falloff = self.falloff(light, d2, -axis)
        x = r2 / dr.select(ok, d2, 1.0)
        omc = x / (1.0 + dr.sqrt(dr.maximum(1.0 - x, 0.0)))  # 1 - cos(theta_max), no cancellation
        one_minus_cos = u.x * omc
        cos_t = 1.0 - one_minus_cos
        sin_t = dr.sqrt(dr.maximum(one_minus_cos * (2.0 - one_minus_cos), 0.0))
        phi = 2.0 * dr.pi * u.y
        direction = mi.Frame3f(axis).to_world(mi.Vector3f(sin_t * dr.cos(phi), sin_t * dr.sin(phi), cos_t))
        cos_a = dr.dot(direction, axis)
        dist = d * cos_a - dr.sqrt(dr.maximum(r2 - d2 * (1.0 - cos_a * cos_a), 0.0))
        radiance = mi.Color3f(*[float(x) for x in light.intensity]) * (falloff / (math.pi * r2))
        pdf = 1.0 / (2.0 * math.pi * dr.select(ok, omc, 1.0))
        ok &= (dr.max(radiance) > 0.0) & (omc > 0.0)
        f, bsdf_pdf = bsdf.eval_pdf(ctx, si, si.to_local(direction), ok)
        ok &= dr.max(f) > 0.0
        vis = self.visibility(scene, si.spawn_ray_to(si.p + direction * dist), ok)
        w = power_heuristic(pdf, bsdf_pdf)
        return dr.select(ok, f * radiance * (vis * w / pdf), 0.0)

    def hit_sphere(self, light, ray, t_max, prev_pdf, prev_delta, active):
        """The radiance a ray collects where it enters sphere light `light` before t_max,
        weighed against `sample_sphere` (lights.wgsl hit_sphere_light); 0 from inside."""
        pos = mi.Point3f(*[float(x) for x in light.position])
        r2 = float(light.radius) ** 2
        oc = ray.o - pos
        d2 = dr.squared_norm(oc)
        b = dr.dot(oc, ray.d)
        f = oc - b * ray.d
        disc = r2 - dr.squared_norm(f)
        t = -b - dr.sqrt(dr.maximum(disc, 0.0))
        ok = active & (d2 > r2) & (b < 0.0) & (disc >= 0.0) & (t > 0.0) & (t < t_max)
        falloff = self.falloff(light, d2, oc / dr.sqrt(dr.select(ok, d2, 1.0)))
        radiance = mi.Color3f(*[float(x) for x in light.intensity]) * (falloff / (math.pi * r2))
        x = r2 / dr.select(ok, d2, 1.0)
        omc = x / (1.0 + dr.sqrt(dr.maximum(1.0 - x, 0.0)))
        light_pdf = 1.0 / (2.0 * math.pi * dr.select(omc > 0.0, omc, 1.0))
        w = dr.select(prev_delta, 1.0, power_heuristic(prev_pdf, light_pdf))
        return dr.select(ok, radiance * w, 0.0)

    @staticmethod
    def falloff(light, d2, from_light):
        """Bevy's range window at squared distance d2 from the light's centre, times the spot
        cone factor towards the unit direction `from_light` (from the centre outwards)."""
        falloff = range_falloff(d2, light.inverse_range_squared)
        if light.kind == "spot":
            fwd = mi.Vector3f(*[float(x) for x in light.direction])
            a = dr.clip(dr.dot(fwd, from_light) * light.spot_scale + light.spot_offset, 0.0, 1.0)
            falloff = falloff * a * a
        return falloff

    def sun_disc(self, light):
        """A sun disc's axis (towards the light), radiance, and cone density."""
        d = -np.asarray(light.direction, dtype=np.float64)
        axis = d / np.linalg.norm(d)
        omc = float(light.one_minus_cos)
        radiance = [float(x) / (math.pi * omc * (2.0 - omc)) for x in light.intensity]
        return axis, radiance, 1.0 / (2.0 * math.pi * omc)

    def sample_sun(self, scene, sampler, si, bsdf, ctx, light, active):
        """Next-event estimation of a sun disc (lights.wgsl sample_punctual_light): a direction
        uniform in its cone, weighed against BSDF sampling by the power heuristic."""
        axis, radiance, pdf = self.sun_disc(light)
        omc = float(light.one_minus_cos)
        u = sampler.next_2d(active)
        one_minus_cos = u.x * omc
        cos_t = 1.0 - one_minus_cos
        sin_t = dr.sqrt(dr.maximum(one_minus_cos * (2.0 - one_minus_cos), 0.0))
        phi = 2.0 * dr.pi * u.y
        frame = mi.Frame3f(mi.Vector3f(*[float(x) for x in axis]))
        direction = frame.to_world(mi.Vector3f(sin_t * dr.cos(phi), sin_t * dr.sin(phi), cos_t))
        f, bsdf_pdf = bsdf.eval_pdf(ctx, si, si.to_local(direction), active)
        ok = active & (dr.max(f) > 0.0)
        vis = self.visibility(scene, si.spawn_ray(direction), ok)
        w = power_heuristic(mi.Float(pdf), bsdf_pdf)
        return dr.select(ok, f * mi.Color3f(*radiance) * (vis * w / pdf), 0.0)

    def hit_sun(self, light, d, prev_pdf, prev_delta, active):
        """The radiance an escaping ray collects from sun disc `light` (lights.wgsl
        hit_sun_disc), weighed against `sample_sun`."""
        axis, radiance, pdf = self.sun_disc(light)
        inside = 1.0 - dr.dot(d, mi.Vector3f(*[float(x) for x in axis])) <= float(light.one_minus_cos)
        w = dr.select(prev_delta, 1.0, power_heuristic(prev_pdf, mi.Float(pdf)))
        return dr.select(active & inside, mi.Color3f(*radiance) * w, 0.0)

    def sample_punctual(self, scene, si, bsdf, ctx, light, active):
        if light.kind == "directional":
            d = -np.asarray(light.direction, dtype=np.float64)
            direction = mi.Vector3f(*[float(x) for x in d])
            radiance = mi.Color3f(*[float(x) for x in light.intensity])
            ray = si.spawn_ray(direction)
            ok = mi.Bool(active)
        else:
            pos = mi.Point3f(*[float(x) for x in light.position])
            to_centre = pos - si.p
            d2 = dr.squared_norm(to_centre)
            ok = active & (d2 > 0.0)
            d = dr.sqrt(dr.select(ok, d2, 1.0))
            direction = to_centre / d
            falloff = self.falloff(light, d2, -direction)
            radiance = mi.Color3f(*[float(x) for x in light.intensity]) * (falloff / dr.select(ok, d2, 1.0))
            ray = si.spawn_ray_to(pos)
        ok &= dr.max(radiance) > 0.0
        f = bsdf.eval(ctx, si, si.to_local(direction), ok)
        ok &= dr.max(f) > 0.0
        vis = self.visibility(scene, ray, ok)
        return dr.select(ok, f * radiance * vis, 0.0)

    # -- the path --------------------------------------------------------------------------

    @dr.syntax
    def sample(self, scene, sampler, ray, medium=None, active=True):
        ctx = mi.BSDFContext()
        ray = mi.Ray3f(ray)
        active = mi.Bool(active)
        L = mi.Spectrum(0.0)
        beta = mi.Spectrum(1.0)
        depth = mi.UInt32(0)
        prev_pdf = mi.Float(0.0)
        prev_delta = mi.Bool(True)
        sigma = mi.Spectrum(0.0)
        max_bounces = self.max_depth - 1
        background = mi.Spectrum(*self.background)
        ambient = mi.Spectrum(*self.ambient)
        spheres = [l for l in self.lights if l.kind != "directional" and l.radius > 0.0]
        suns = [l for l in self.lights if l.kind == "directional" and l.one_minus_cos > 0.0]

        while dr.hint(active, max_iterations=-1, label="bevy_path_tracer reference"):
            si, t = self.intersect(scene, sampler, ray, depth == 0, active)
            miss = active & NOT(si.is_valid())
            if dr.hint(len(spheres) > 0, mode="scalar"):
                # Before absorption, as the tracer adds them (path.wgsl shade_hit).
                t_max = dr.select(miss, dr.inf, t)
                for light in spheres:
                    L = L + beta * self.hit_sphere(light, ray, t_max, prev_pdf, prev_delta, active & (depth > 0))
            env = background + dr.select(depth > 0, ambient, mi.Spectrum(0.0))
            for light in suns:
                env = env + self.hit_sun(light, ray.d, prev_pdf, prev_delta, miss & (depth > 0))
            if dr.hint(self.env_size is not None, mode="scalar"):
                idx, sin_theta = self.env_texel(ray.d)
                sky = self.env_radiance(idx, miss)
                if dr.hint(self.env_total > 0.0, mode="scalar"):
                    env_w = dr.select(prev_delta, 1.0, power_heuristic(prev_pdf, self.env_pdf(idx, sin_theta, miss)))
                    sky = sky * env_w
                env = env + sky
            L = dr.select(miss, L + beta * env, L)
            active &= si.is_valid()

            if dr.hint(self.has_absorption, mode="scalar"):
                beta = dr.select(active, beta * dr.exp(-sigma * t), beta)

            bsdf = si.bsdf(ray)
            unlit = active & (bsdf.eval_attribute_1("unlit", si, active) > 0.5)
            L = dr.select(unlit, L + beta * bsdf.eval_attribute_3("unlit_radiance", si, unlit), L)
            active &= NOT(unlit)

            le = bsdf.eval_attribute_3("emission", si, active)
            if dr.hint(self.one_sided_emission, mode="scalar"):
                le = dr.select(dr.dot(si.n, ray.d) < 0.0, le, 0.0)
            emit = active & (dr.max(le) > 0.0)
            if dr.hint(self.n_emissive > 0, mode="scalar"):
                cos_l = dr.abs(dr.dot(si.n, ray.d))
                lum = bsdf.eval_attribute_1("emissive_luminance", si, emit)
                light_pdf = dr.select(cos_l > 0.0, lum * t * t / (self.total_power * dr.select(cos_l > 0.0, cos_l, 1.0)), 0.0)
                w = dr.select(prev_delta, 1.0, power_heuristic(prev_pdf, light_pdf))
            else:
                w = mi.Float(1.0)
            L = dr.select(emit, L + beta * le * w, L)

            active &= depth < max_bounces
            is_delta = bsdf.eval_attribute_1("is_delta", si, active) > 0.5
            nee = active & NOT(is_delta)
            if dr.hint(self.n_emissive > 0, mode="scalar"):
                L = L + beta * self.sample_emissive(scene, sampler, si, bsdf, ctx, nee)
            if dr.hint(self.env_total > 0.0, mode="scalar"):
                L = L + beta * self.sample_env(scene, sampler, si, bsdf, ctx, nee)
            for light in self.lights:
                if dr.hint(light.kind != "directional" and light.radius > 0.0, mode="scalar"):
                    # A sphere seen from outside, else (from inside) a point at its centre.
                    pos = mi.Point3f(*[float(x) for x in light.position])
                    outside = dr.squared_norm(pos - si.p) > float(light.radius) ** 2
                    L = L + beta * self.sample_sphere(scene, sampler, si, bsdf, ctx, light, nee & outside)
                    L = L + beta * self.sample_punctual(scene, si, bsdf, ctx, light, nee & NOT(outside))
                elif dr.hint(light.kind == "directional" and light.one_minus_cos > 0.0, mode="scalar"):
                    L = L + beta * self.sample_sun(scene, sampler, si, bsdf, ctx, light, nee)
                else:
                    L = L + beta * self.sample_punctual(scene, si, bsdf, ctx, light, nee)

            bs, weight = bsdf.sample(ctx, si, sampler.next_1d(active), sampler.next_2d(active), active)
            active &= (bs.pdf > 0.0) & (dr.max(weight) > 0.0)
            wi_w = si.to_world(bs.wo)
            beta = dr.select(active, beta * weight, beta)
            prev_pdf = bs.pdf
            prev_delta = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)

            if dr.hint(self.has_absorption, mode="scalar"):
                crossing = dr.dot(wi_w, si.n) * dr.dot(ray.d, si.n) > 0.0
                thin = bsdf.eval_attribute_1("thin", si, active) > 0.5
                front = dr.dot(si.n, ray.d) < 0.0
                sig = bsdf.eval_attribute_3("absorption", si, active & crossing & NOT(thin))
                sigma = dr.select(active & crossing & NOT(thin), dr.select(front, sig, mi.Spectrum(0.0)), sigma)

            if dr.hint(self.rr_depth > 0, mode="scalar"):
                rr = active & (depth + 1 >= self.rr_depth)
                survive = dr.clip(dr.max(beta), 0.05, 1.0)
                u_rr = sampler.next_1d(rr)
                active &= NOT(rr) | (u_rr < survive)
                beta = dr.select(rr, beta / survive, beta)

            ray = si.spawn_ray(wi_w)
            depth += 1

        return L, mi.Bool(True), []

    def aov_names(self):
        return []

    def to_string(self):
        return f"ReferenceIntegrator[max_depth={self.max_depth}]"
