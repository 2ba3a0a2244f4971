#!/usr/bin/env python3
"""Mitsuba 3 reference images of glTF scenes in bevy_path_tracer's material and light model.

    python tools/reference/reference.py scene.gltf|.glb --out ref.exr --spp N --size WxH
        [--camera K] [--max-bounces B] [--background r,g,b] [--ambient r,g,b]
        [--variant llvm_ad_rgb|scalar_rgb|cuda_ad_rgb] [--passes K] [--seed S]
        [--var-out var.exr] [--exposure-ev100 EV] [--integrator reference|path]

Writes a linear float32 RGB EXR of scene-referred radiance (Bevy's units, before exposure and
tonemapping) and a sidecar JSON (same stem, .json) recording how it was made. See README.md in
this folder for the conventions.
"""

import argparse
import datetime
import json
import math
import os
import shlex
import sys
import time
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

DEFAULT_LLVM = "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"


def parse_triple(s):
    v = [float(x) for x in s.split(",")]
    if len(v) == 1:
        v = v * 3
    if len(v) != 3:
        raise argparse.ArgumentTypeError("expected r,g,b")
    return v


def parse_size(s):
    w, h = s.lower().split("x")
    return int(w), int(h)


def build_parser():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scene", help="a .gltf or .glb file")
    p.add_argument("--out", required=True, help="output .exr (a .json sidecar is written next to it)")
    p.add_argument("--spp", type=int, required=True, help="samples per pixel in total")
    p.add_argument("--size", type=parse_size, required=True, help="WxH")
    p.add_argument("--camera", type=int, default=0,
                   help="which glTF camera, in scene traversal order (default 0, the one Bevy activates)")
    p.add_argument("--max-bounces", type=int, default=8,
                   help="bevy_path_tracer's PathTracer::max_bounces (default 8); Mitsuba max_depth = B + 1")
    p.add_argument("--background", type=parse_triple, default=[0.0, 0.0, 0.0],
                   help="radiance of escaping rays, camera rays included (Bevy's clear colour, linear)")
    p.add_argument("--env", default=None,
                   help="equirectangular .hdr/.exr environment that escaping rays see instead of the "
                        "background (PathTracedEnvironment: centre column along -Z, top row +Y; "
                        "intensity 1, no rotation), light-sampled by luminance as the tracer does")
    p.add_argument("--env-bsdf-only", action="store_true",
                   help="find the environment by BSDF sampling alone (a cross-check of its light "
                        "sampling: the same mean, more noise)")
    p.add_argument("--ambient", type=parse_triple, default=[0.0, 0.0, 0.0],
                   help="Bevy's ambient light (colour x brightness, nits), added to rays escaping after "
                        "the first bounce (default 0)")
    p.add_argument("--exposure-ev100", type=float, default=9.7,
                   help="camera EV100 for unlit surfaces, which emit base colour / exposure (Bevy's default 9.7)")
    p.add_argument("--variant", default="llvm_ad_rgb", choices=["llvm_ad_rgb", "scalar_rgb", "cuda_ad_rgb"])
    p.add_argument("--passes", type=int, default=0,
                   help="independent renders (seeds) to split --spp into; 0 picks a count that keeps "
                        "each pass under ~4M samples. With 2 or more the per-pixel variance of the mean is "
                        "estimated from the spread between passes")
    p.add_argument("--var-out", default=None,
                   help="also write the per-pixel variance of the mean (RGB, from the passes) to this EXR")
    p.add_argument("--seed", type=int, default=0, help="seed of the first pass (pass i uses seed + i)")
    p.add_argument("--integrator", default="reference", choices=["reference", "path"],
                   help="'reference' (default): this tool's path tracer with the tracer's conventions; "
                        "'path': Mitsuba's own path integrator, as a cross-check (one-sided emitters, "
                        "no punctual lights, no unlit, no alpha, no culling, no ambient)")
    p.add_argument("--fallback-camera", default="front", choices=["front", "viewer"],
                   help="camera for a file without one: 'front' (default) fills the view with the bounding "
                        "box's front face from +Z, yfov 45 degrees; 'viewer' reproduces the glTF viewer's "
                        "framing_transform (src/scene_file.rs). See README.md")
    p.add_argument("--rr-depth", type=int, default=0,
                   help="Russian roulette from this bounce on (0, the default: never)")
    p.add_argument("--no-punctual-lights", action="store_true",
                   help="leave out the file's KHR_lights_punctual lights (a scene lit by --background "
                        "or --env alone; the test despawns the same lights on its side)")
    p.add_argument("--one-sided-emission", action="store_true",
                   help="debugging: emit from front faces only, as Mitsuba's area emitter does")
    return p


def build_scene(args):
    """Sets the Mitsuba variant and builds the scene (integrator, sensor, shapes) that `main`
    renders, from parsed `build_parser()` arguments. Returns a namespace with `scene` (for
    `mi.render`), `scene_desc`, `cam`, `width`, `height`, `max_depth`, `lo`, `hi`, `near_clip`,
    `far_clip` and `t_load` (seconds). Also used by convergence.py."""
    import types

    import numpy as np
    import drjit as dr
    import mitsuba as mi

    mi.set_variant(args.variant)
    import bevy_bsdf
    import gltf_scene
    from reference_integrator import ReferenceIntegrator

    bevy_bsdf.register()
    width, height = args.size
    aspect = width / height
    exposure = 2.0 ** (-args.exposure_ev100) / 1.2  # bevy_camera Exposure::exposure()

    t_load = time.time()
    scene_desc = gltf_scene.load(args.scene, exposure=exposure)
    if args.no_punctual_lights:
        scene_desc.lights = []
    if not scene_desc.primitives:
        sys.exit("error: the scene has no triangles")

    # -- camera ------------------------------------------------------------------------
    if scene_desc.cameras:
        if not (0 <= args.camera < len(scene_desc.cameras)):
            sys.exit(f"error: --camera {args.camera}: the file has {len(scene_desc.cameras)} camera(s)")
        cam = scene_desc.cameras[args.camera]
    else:
        if args.fallback_camera == "viewer":
            cam = gltf_scene.viewer_camera(scene_desc)
        else:
            cam = gltf_scene.fallback_camera(scene_desc, aspect)
        print(f"note: the file has no camera; using the {args.fallback_camera!r} fallback camera "
              "(see README.md)", file=sys.stderr)
    lo, hi = scene_desc.bounds
    eye = cam.world[:3, 3]
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    far_dist = float(np.max(np.linalg.norm(corners - eye, axis=1)))
    far_clip = max(10.0 * far_dist, 1.0)
    # bevy_path_tracer starts camera rays on the near plane (path_trace.wgsl camera_ray), so a
    # glTF camera's znear is kept; it cuts geometry only where Bevy's camera would.
    near_clip = cam.znear
    # glTF cameras look down -Z with +Y up and +X to the right; Mitsuba's look down +Z with +Y
    # up and +X to the left of the image. to_world = camera world x diag(-1, 1, -1, 1).
    to_world = cam.world @ np.diag([-1.0, 1.0, -1.0, 1.0])

    # -- materials ------------------------------------------------------------------------
    addr = {"clamp": bevy_bsdf.ADDRESS_CLAMP, "repeat": bevy_bsdf.ADDRESS_REPEAT, "mirror": bevy_bsdf.ADDRESS_MIRROR}
    textures = {}

    def tex(ti):
        if ti is None:
            return None
        if ti not in textures:
            t = scene_desc.textures[ti]
            textures[ti] = bevy_bsdf.Texture(t["texels"], addr[t["wrap_u"]], addr[t["wrap_v"]], t["nearest"])
        return textures[ti]

    bsdfs = []
    for m in scene_desc.materials:
        p = bevy_bsdf.MaterialParams()
        for k in ("name", "base_color", "emissive", "perceptual_roughness", "metallic", "f0_dielectric",
                  "specular_transmission", "diffuse_transmission", "ior", "thickness", "absorption", "unlit",
                  "alpha_mode", "alpha_cutoff", "cull", "uv_transform", "uv_offset"):
            setattr(p, k, getattr(m, k))
        p.exposure = exposure
        p.base_color_texture = tex(m.base_color_texture)
        p.emissive_texture = tex(m.emissive_texture)
        p.metallic_roughness_texture = tex(m.metallic_roughness_texture)
        p.normal_map_texture = tex(m.normal_map_texture)
        p.flip_normal_map_y = m.flip_normal_map_y
        p.has_tangents = p.normal_map_texture is not None
        b = bevy_bsdf.BevyStandardBSDF()
        b.configure(p)
        bsdfs.append(b)

    has_alpha = any(m.alpha_mode != "opaque" for m in scene_desc.materials)
    has_cull = any(m.cull != 0 for m in scene_desc.materials)
    has_absorption = any(m.thickness > 0 and max(m.absorption) > 0 for m in scene_desc.materials)
    if args.integrator == "path":
        for what, present in (("alpha modes", has_alpha), ("face culling", has_cull),
                              ("punctual lights", bool(scene_desc.lights)),
                              ("unlit materials", any(m.unlit for m in scene_desc.materials)),
                              ("emissive textures", any(m.emissive_texture is not None for m in scene_desc.materials)),
                              ("absorption", has_absorption), ("ambient light", max(args.ambient) > 0)):
            if present:
                scene_desc.warn(f"--integrator path ignores {what}")
        scene_desc.warn("--integrator path: emitters are one-sided (Mitsuba's area emitter)")

    # -- shapes ---------------------------------------------------------------------------
    shapes = {}
    emissive = dict(p0=[], p1=[], p2=[], uv0=[], uv1=[], uv2=[], lum=[], bsdfs=[])
    for i, prim in enumerate(scene_desc.primitives):
        mat = scene_desc.materials[prim.material]
        n_v = len(prim.positions)
        props = mi.Properties("mesh")
        lum = bevy_bsdf.luminance(mat.emissive)
        if args.integrator == "path" and lum > 0 and not mat.unlit:
            props["emitter"] = mi.load_dict({"type": "area", "radiance": {"type": "rgb", "value": list(mat.emissive)}})
        mesh = mi.Mesh(f"{i}_{prim.name}", n_v, len(prim.indices), props,
                       has_vertex_normals=prim.normals is not None, has_vertex_texcoords=True)
        params = mi.traverse(mesh)
        jit = bevy_bsdf.IS_JIT
        fbuf = lambda a: (mi.Float if jit else dr.scalar.ArrayXf)(np.ascontiguousarray(a, dtype=np.float32).ravel())
        params["vertex_positions"] = fbuf(prim.positions)
        params["faces"] = (mi.UInt32 if jit else dr.scalar.ArrayXu)(
            np.ascontiguousarray(prim.indices, dtype=np.uint32).ravel())
        if prim.normals is not None:
            params["vertex_normals"] = fbuf(prim.normals)
        params["vertex_texcoords"] = fbuf(prim.uvs)
        params.update()
        if bsdfs[prim.material].params.has_tangents:
            # Normal maps read these in bevy_bsdf.ShadingFrame; a mesh without tangents gets zeros,
            # which leave its normals unmapped, as the tracer leaves them.
            t = prim.tangents if prim.tangents is not None else np.zeros((n_v, 4))
            mesh.add_attribute("vertex_tangent", 3, fbuf(t[:, :3]))
            mesh.add_attribute("face_tangent_sign", 1, fbuf(t[prim.indices[:, 0], 3]))
        mesh.set_bsdf(bsdfs[prim.material])
        shapes[f"shape_{i}"] = mesh
        if lum > 0 and not mat.unlit:
            tri = prim.indices
            for k in range(3):
                emissive[f"p{k}"].append(prim.positions[tri[:, k]])
                emissive[f"uv{k}"].append(prim.uvs[tri[:, k]])
            emissive["lum"].append(np.full(len(tri), lum))
            emissive["bsdfs"].extend([bsdfs[prim.material]] * len(tri))
    for k in ("p0", "p1", "p2", "uv0", "uv1", "uv2", "lum"):
        emissive[k] = np.concatenate(emissive[k]) if emissive[k] else np.zeros((0, 3))

    max_depth = args.max_bounces + 1
    environment = None
    if args.env is not None:
        if args.integrator != "reference":
            sys.exit("error: --env needs the reference integrator")
        if max(args.background) > 0:
            sys.exit("error: --background and --env exclude each other")
        bitmap = mi.Bitmap(args.env).convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float32, False)
        environment = np.array(bitmap, dtype=np.float32)
        if not np.all(np.isfinite(environment)):
            sys.exit(f"error: --env {args.env}: texels that are not finite")
    if args.integrator == "reference":
        integrator = ReferenceIntegrator()
        integrator.configure(max_depth, args.background, args.ambient, scene_desc.lights, emissive,
                             has_alpha, has_cull, has_absorption, rr_depth=args.rr_depth,
                             one_sided_emission=args.one_sided_emission, environment=environment,
                             env_light_sampling=not args.env_bsdf_only)
    else:
        integrator = mi.load_dict({"type": "path", "max_depth": max_depth,
                                   "rr_depth": args.rr_depth if args.rr_depth > 0 else max_depth + 100,
                                   "hide_emitters": False})

    scene_dict = {
        "type": "scene",
        "integrator": integrator,
        "sensor": {
            "type": "perspective",
            "fov_axis": "y",
            "fov": math.degrees(cam.yfov),
            "near_clip": near_clip,
            "far_clip": far_clip,
            "to_world": mi.ScalarTransform4f(to_world.tolist()),
            "film": {"type": "hdrfilm", "width": width, "height": height, "pixel_format": "rgb",
                     "component_format": "float32", "rfilter": {"type": "box"}},
            "sampler": {"type": "independent", "sample_count": 1},
        },
    }
    if max(args.background) > 0 and args.integrator == "path":
        scene_dict["background"] = {"type": "constant", "radiance": {"type": "rgb", "value": list(args.background)}}
    scene_dict.update(shapes)
    scene = mi.load_dict(scene_dict)
    t_load = time.time() - t_load


    return types.SimpleNamespace(scene=scene, scene_desc=scene_desc, cam=cam, width=width, height=height,
                                 max_depth=max_depth, lo=lo, hi=hi, near_clip=near_clip,
                                 far_clip=far_clip, t_load=t_load)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(argv)
    if args.variant.startswith("llvm") and "DRJIT_LIBLLVM_PATH" not in os.environ and os.path.exists(DEFAULT_LLVM):
        os.environ["DRJIT_LIBLLVM_PATH"] = DEFAULT_LLVM

    if args.variant.startswith("scalar"):
        sys.exit("error: scalar_rgb cannot run this tool: its BSDF and integrator are Python, which a "
                 "scalar variant calls once per sample with Python float semantics (a division by zero "
                 "in a lobe that is computed and then discarded raises instead of giving inf), and "
                 "Mitsuba itself warns that Python integrators perform terribly there. Use llvm_ad_rgb "
                 "(or cuda_ad_rgb).")
    import numpy as np
    import drjit as dr
    import mitsuba as mi

    b = build_scene(args)
    scene_desc, cam, scene, t_load = b.scene_desc, b.cam, b.scene, b.t_load
    width, height, max_depth = b.width, b.height, b.max_depth
    lo, hi, near_clip, far_clip = b.lo, b.hi, b.near_clip, b.far_clip

    # -- render -------------------------------------------------------------------------
    passes = args.passes
    if passes <= 0:
        per_pass_budget = 1 << 22
        passes = max(1, math.ceil(args.spp * width * height / per_pass_budget))
    passes = min(passes, args.spp)
    spp_pass = [args.spp // passes + (1 if i < args.spp % passes else 0) for i in range(passes)]
    total = np.zeros((height, width, 3))
    total_sq = np.zeros((height, width, 3))
    lum_w = np.array([0.2126, 0.7152, 0.0722])
    total_y = np.zeros((height, width))
    total_y_sq = np.zeros((height, width))
    t0 = time.time()
    for i, n in enumerate(spp_pass):
        img = np.array(mi.render(scene, seed=args.seed + i, spp=n), dtype=np.float64)[:, :, :3]
        total += img * n
        total_sq += img * img * n  # pass means, weighted by their sample counts
        y = img @ lum_w
        total_y += y * n
        total_y_sq += y * y * n
        elapsed = time.time() - t0
        done = sum(spp_pass[: i + 1])
        print(f"pass {i + 1}/{passes}: {n} spp, {done}/{args.spp} spp in {elapsed:.1f} s", file=sys.stderr)
    render_seconds = time.time() - t0
    mean = total / args.spp
    variance_of_mean = None
    if passes >= 2:
        # The pass means m_i (n_i samples) estimate the pixel with variance s^2 / n_i; an unbiased
        # estimate of s^2 is sum n_i (m_i - m)^2 / (K - 1), and the mean's variance is s^2 / N.
        s2 = np.maximum(total_sq - args.spp * mean * mean, 0.0) / (passes - 1)
        variance_of_mean = s2 / args.spp
        mean_y = total_y / args.spp
        variance_of_mean_y = np.maximum(total_y_sq - args.spp * mean_y * mean_y, 0.0) / (passes - 1) / args.spp

    nonfinite = int(np.count_nonzero(~np.isfinite(mean)))
    if nonfinite:
        scene_desc.warn(f"{nonfinite} non-finite pixel values in the result")

    # -- write ----------------------------------------------------------------------------
    out = os.path.abspath(args.out)
    os.makedirs(os.path.dirname(out), exist_ok=True)
    command = "python tools/reference/reference.py " + " ".join(shlex.quote(a) for a in argv)
    meta = {
        "command": command,
        "scene": os.path.relpath(os.path.abspath(args.scene), os.getcwd()),
        # Which bytes were rendered, should the file change later.
        "scene_bytes": os.path.getsize(args.scene),
        "scene_crc32": f"{zlib.crc32(open(args.scene, 'rb').read()):08x}",
        "variant": args.variant,
        "mitsuba_version": mi.__version__,
        "drjit_version": dr.__version__,
        "integrator": args.integrator,
        "spp": args.spp,
        "passes": passes,
        "seeds": f"{args.seed}..{args.seed + passes - 1}",
        "size": [width, height],
        "max_bounces": args.max_bounces,
        "mitsuba_max_depth": max_depth,
        "background": args.background,
        "environment": None if args.env is None else {
            "file": os.path.relpath(os.path.abspath(args.env), os.getcwd()),
            "crc32": f"{zlib.crc32(open(args.env, 'rb').read()):08x}",
            "intensity": 1.0,
            "rotation": "identity",
        },
        "ambient": args.ambient,
        "punctual_lights": not args.no_punctual_lights,
        "exposure_ev100": args.exposure_ev100,
        "camera": {
            "source": f"fallback ({args.fallback_camera})" if cam.fallback else f"glTF camera {args.camera} ({cam.name})",
            "world_from_camera": cam.world.tolist(),
            "yfov_radians": cam.yfov,
            "scene_bounds_min": [float(v) for v in lo],
            "scene_bounds_max": [float(v) for v in hi],
            "near_clip": near_clip,
            "far_clip": far_clip,
        },
        "units": "linear scene-referred radiance (Bevy nits), before exposure and tonemapping",
        "render_seconds": round(render_seconds, 2),
        "load_seconds": round(t_load, 2),
        "samples_per_second": round(args.spp * width * height / render_seconds, 1),
        "mean_rgb": mean.reshape(-1, 3).mean(axis=0).tolist(),
        "warnings": scene_desc.warnings,
        "notes": scene_desc.notes,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }
    if variance_of_mean is not None:
        ok = mean_y > 1e-6
        rse = np.sqrt(variance_of_mean_y[ok]) / mean_y[ok]
        rse_c = np.sqrt(variance_of_mean) / np.maximum(mean, 1e-30)
        meta["variance"] = {
            "file": os.path.basename(args.var_out) if args.var_out else None,
            "what": "per-pixel variance of the mean (RGB), from the spread of the passes",
            "pixels_with_zero_luminance": int(np.count_nonzero(~ok)),
            "median_relative_std_error_rgb": [float(np.median(rse_c[..., c][mean[..., c] > 1e-6]))
                                              if np.any(mean[..., c] > 1e-6) else None for c in range(3)],
            "relative_std_error_of_image_mean_luminance":
                float(np.sqrt(variance_of_mean_y.sum()) / max(mean_y.sum(), 1e-30)),
            "median_relative_std_error_luminance": float(np.median(rse)) if rse.size else None,
            "mean_relative_std_error_luminance": float(np.mean(rse)) if rse.size else None,
            "max_relative_std_error_luminance": float(np.max(rse)) if rse.size else None,
        }

    def write_exr(path, arr, extra):
        bmp = mi.Bitmap(np.ascontiguousarray(arr, dtype=np.float32), mi.Bitmap.PixelFormat.RGB)
        md = bmp.metadata()
        for k, v in extra.items():
            md[k] = v if isinstance(v, str) else json.dumps(v)
        bmp.write(path)

    exr_meta = {k: meta[k] for k in ("command", "scene", "variant", "mitsuba_version", "integrator",
                                     "spp", "size", "max_bounces", "units")}
    write_exr(out, mean, exr_meta)
    if args.var_out and variance_of_mean is not None:
        write_exr(os.path.abspath(args.var_out), variance_of_mean,
                  dict(exr_meta, content="per-pixel variance of the mean of " + os.path.basename(out)))
    elif args.var_out:
        scene_desc.warn("--var-out needs --passes >= 2; no variance written")
    with open(os.path.splitext(out)[0] + ".json", "w") as f:
        json.dump(meta, f, indent=2)
        f.write("\n")
    print(f"wrote {out}: {args.spp} spp, {width}x{height}, {render_seconds:.1f} s "
          f"({meta['samples_per_second']:.0f} samples/s), mean {meta['mean_rgb']}", file=sys.stderr)


if __name__ == "__main__":
    main()
