#!/usr/bin/env python3
"""Feature smoke test and closed-form checks of reference.py, on glTF scenes it writes itself:

    python tools/reference/smoke_test.py [--variant llvm_ad_rgb] [--keep DIR]

1. Units: a white Lambert floor (specularFactor 0, so F0 = f90 = 0) under one light,
   max_bounces 1, seen straight down; the centre pixels must equal the closed form:
   - directional light, illuminance E at 60 degrees: L = rho / pi * E * cos 60;
   - point light of intensity I candela at height h, range r: L = rho / pi * I / h^2 * window,
     window = saturate(1 - (h^2 / r^2)^2)^2 (Bevy's range falloff);
   - spot light pointing down with inner/outer cones: L = point * saturate(cos*scale+offset)^2
     (the centre is inside the inner cone, so the spot factor is 1);
   - unlit quad: L = base / exposure (EV100 9.7: 2^-9.7 / 1.2).
   - light colour (0.5, 1, 1) is decoded as sRGB (Bevy's Color::srgb_from_array): red is
     0.214 of the others.
   - sphere lights (radius in the light's extras): a point or spot light of radius 1 at height
     2 gives the floor below exactly the point light's value (the spot tilted so that the centre
     sees it between its inner and outer cone); a floor inside a sphere light of radius 3 sees a
     point light at its centre.
2. Everything at once (textures with nearest and bilinear samplers, metallic-roughness map,
   emissive texture, alpha mask and blend, a single-sided quad seen from behind, thick
   absorbing glass, thin glass, a mirrored node, three light kinds, ambient, background): the
   render finishes with finite, non-negative pixels and the tool names what it cannot
   reproduce exactly (a normal map without tangents, vertex colours).
Exits non-zero on failure.
"""

import argparse
import base64
import json
import math
import os
import struct
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
PY = sys.executable


class Builder:
    """A minimal glTF writer: one buffer (base64 data URI), meshes, nodes, materials."""

    def __init__(self):
        self.blob = bytearray()
        self.doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": []}], "nodes": [],
                    "meshes": [], "materials": [], "accessors": [], "bufferViews": [], "buffers": [],
                    "extensionsUsed": []}

    def _view(self, data):
        while len(self.blob) % 4:
            self.blob.append(0)
        off = len(self.blob)
        self.blob += data
        self.doc["bufferViews"].append({"buffer": 0, "byteOffset": off, "byteLength": len(data)})
        return len(self.doc["bufferViews"]) - 1

    def accessor(self, values, ctype, typ):
        fmt = {5126: "f", 5123: "H", 5125: "I", 5121: "B"}[ctype]
        flat = [x for v in values for x in (v if isinstance(v, (list, tuple)) else [v])]
        view = self._view(struct.pack("<" + fmt * len(flat), *flat))
        acc = {"bufferView": view, "componentType": ctype, "count": len(values), "type": typ}
        if typ == "VEC3" and ctype == 5126:
            acc["min"] = [min(v[i] for v in values) for i in range(3)]
            acc["max"] = [max(v[i] for v in values) for i in range(3)]
        self.doc["accessors"].append(acc)
        return len(self.doc["accessors"]) - 1

    def mesh(self, positions, normals, uvs, indices, material, extra_attrs=None):
        attrs = {"POSITION": self.accessor(positions, 5126, "VEC3")}
        if normals is not None:
            attrs["NORMAL"] = self.accessor(normals, 5126, "VEC3")
        if uvs is not None:
            attrs["TEXCOORD_0"] = self.accessor(uvs, 5126, "VEC2")
        for k, (vals, ct, ty) in (extra_attrs or {}).items():
            attrs[k] = self.accessor(vals, ct, ty)
        prim = {"attributes": attrs, "indices": self.accessor(indices, 5125, "SCALAR"), "material": material}
        self.doc["meshes"].append({"primitives": [prim]})
        return len(self.doc["meshes"]) - 1

    def quad(self, half, material, z=0.0, uv_scale=1.0):
        """A square in the XY plane facing +Z."""
        p = [(-half, -half, z), (half, -half, z), (half, half, z), (-half, half, z)]
        n = [(0.0, 0.0, 1.0)] * 4
        uv = [(0.0, uv_scale), (uv_scale, uv_scale), (uv_scale, 0.0), (0.0, 0.0)]
        return self.mesh(p, n, uv, [0, 1, 2, 0, 2, 3], material)

    def sphere(self, radius, material, segments=24, rings=12):
        p, n, uv, idx = [], [], [], []
        for r in range(rings + 1):
            th = math.pi * r / rings
            for s in range(segments + 1):
                ph = 2 * math.pi * s / segments
                d = (math.sin(th) * math.cos(ph), math.cos(th), math.sin(th) * math.sin(ph))
                p.append(tuple(radius * x for x in d))
                n.append(d)
                uv.append((s / segments, r / rings))
        for r in range(rings):
            for s in range(segments):
                a = r * (segments + 1) + s
                b = a + segments + 1
                idx += [a, a + 1, b, a + 1, b + 1, b]
        return self.mesh(p, n, uv, idx, material)

    def node(self, root=True, **kw):
        self.doc["nodes"].append(kw)
        i = len(self.doc["nodes"]) - 1
        if root:
            self.doc["scenes"][0]["nodes"].append(i)
        return i

    def material(self, **kw):
        self.doc["materials"].append(kw)
        for e in kw.get("extensions", {}):
            if e not in self.doc["extensionsUsed"]:
                self.doc["extensionsUsed"].append(e)
        return len(self.doc["materials"]) - 1

    def use(self, ext):
        if ext not in self.doc["extensionsUsed"]:
            self.doc["extensionsUsed"].append(ext)

    def image(self, rgba_uint8, tmpdir):
        import numpy as np
        import mitsuba as mi
        path = os.path.join(tmpdir, f"img{len(self.doc.get('images', []))}.png")
        mi.Bitmap(np.ascontiguousarray(rgba_uint8), mi.Bitmap.PixelFormat.RGBA).write(path)
        with open(path, "rb") as f:
            view = self._view(f.read())
        self.doc.setdefault("images", []).append({"bufferView": view, "mimeType": "image/png"})
        return len(self.doc["images"]) - 1

    def texture(self, image, mag=None, wrap=10497):
        s = {"wrapS": wrap, "wrapT": wrap}
        if mag is not None:
            s["magFilter"] = mag
        self.doc.setdefault("samplers", []).append(s)
        self.doc.setdefault("textures", []).append({"source": image, "sampler": len(self.doc["samplers"]) - 1})
        return len(self.doc["textures"]) - 1

    def camera_looking_down(self, height, yfov=0.5):
        self.doc.setdefault("cameras", []).append({"type": "perspective", "perspective": {"yfov": yfov, "znear": 0.01}})
        # Rotate -90 degrees about X: the camera's -Z looks down -Y... we keep the floor in XY
        # and look down -Z instead, so no rotation is needed.
        return self.node(camera=len(self.doc["cameras"]) - 1, translation=[0.0, 0.0, height])

    def light(self, node_kw, **light):
        self.use("KHR_lights_punctual")
        ext = self.doc.setdefault("extensions", {}).setdefault("KHR_lights_punctual", {"lights": []})
        ext["lights"].append(light)
        node_kw.setdefault("extensions", {})["KHR_lights_punctual"] = {"light": len(ext["lights"]) - 1}
        return self.node(**node_kw)

    def write(self, path):
        self.doc["buffers"] = [{"byteLength": len(self.blob),
                                "uri": "data:application/octet-stream;base64," + base64.b64encode(bytes(self.blob)).decode()}]
        with open(path, "w") as f:
            json.dump(self.doc, f)


def render(scene, out, variant, extra):
    cmd = [PY, os.path.join(HERE, "reference.py"), scene, "--out", out, "--variant", variant] + extra
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        print(r.stdout, r.stderr)
        raise SystemExit(f"render failed: {' '.join(cmd)}")
    import numpy as np
    import mitsuba as mi
    return np.array(mi.Bitmap(out))[:, :, :3].astype(np.float64), r.stderr


def lambert_floor(b, rho=0.8):
    b.use("KHR_materials_specular")
    m = b.material(pbrMetallicRoughness={"baseColorFactor": [rho, rho, rho, 1], "metallicFactor": 0,
                                         "roughnessFactor": 1}, doubleSided=True,
                   extensions={"KHR_materials_specular": {"specularFactor": 0.0}})
    b.node(mesh=b.quad(50.0, m))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--variant", default="llvm_ad_rgb")
    ap.add_argument("--keep", default=None, help="keep the scenes and images in this folder")
    args = ap.parse_args()
    if args.variant.startswith("llvm") and "DRJIT_LIBLLVM_PATH" not in os.environ:
        if os.path.exists("/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"):
            os.environ["DRJIT_LIBLLVM_PATH"] = "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"
    import numpy as np
    import mitsuba as mi
    mi.set_variant("scalar_rgb")

    tmp = args.keep or tempfile.mkdtemp(prefix="reference_smoke_")
    os.makedirs(tmp, exist_ok=True)
    failures = []

    def check(name, got, want, rel=0.01):
        ok = abs(got - want) <= rel * abs(want) + 1e-7
        print(f"{'ok  ' if ok else 'FAIL'} {name}: {got:.6g} vs {want:.6g}")
        if not ok:
            failures.append(name)

    rho = 0.8
    common = ["--spp", "256", "--size", "16x16", "--max-bounces", "1"]

    def centre(img):
        return img[6:10, 6:10].mean(axis=(0, 1))

    # directional light at 60 degrees from the normal, 10 lux, colour (0.5, 1, 1)
    b = Builder()
    lambert_floor(b, rho)
    b.camera_looking_down(5.0)
    ang = math.radians(60.0)
    # The light shines along its node's -Z: rotate -Z towards (sin, 0, -cos), i.e. about Y.
    q = [0.0, math.sin(ang / 2), 0.0, math.cos(ang / 2)]
    b.light({"rotation": q}, type="directional", intensity=10.0, color=[0.5, 1.0, 1.0])
    path = os.path.join(tmp, "directional.gltf")
    b.write(path)
    img, _ = render(path, os.path.join(tmp, "directional.exr"), args.variant, common)
    want = rho / math.pi * 10.0 * math.cos(ang)
    c = centre(img)
    check("directional light (green)", c[1], want)
    red = ((0.5 + 0.055) / 1.055) ** 2.4
    check("directional light colour decoded as sRGB (red)", c[0], want * red)

    # point light 2 above the floor, 3 cd, range 4
    b = Builder()
    lambert_floor(b, rho)
    b.camera_looking_down(5.0, yfov=0.02)
    b.light({"translation": [0.0, 0.0, 2.0]}, type="point", intensity=3.0, range=4.0)
    path = os.path.join(tmp, "point.gltf")
    b.write(path)
    img, _ = render(path, os.path.join(tmp, "point.exr"), args.variant, common)
    window = max(0.0, min(1.0, 1 - (4.0 / 16.0) ** 2)) ** 2
    check("point light with range window", centre(img)[1], rho / math.pi * 3.0 / 4.0 * window)

    # point light without range: Bevy's loader uses range 20
    b = Builder()
    lambert_floor(b, rho)
    b.camera_looking_down(5.0, yfov=0.02)
    b.light({"translation": [0.0, 0.0, 10.0]}, type="point", intensity=50.0)
    path = os.path.join(tmp, "point_default_range.gltf")
    b.write(path)
    img, _ = render(path, os.path.join(tmp, "point_default_range.exr"), args.variant, common)
    window = max(0.0, min(1.0, 1 - (100.0 / 400.0) ** 2)) ** 2
    check("point light, default range 20", centre(img)[1], rho / math.pi * 50.0 / 100.0 * window)

    # spot light pointing down (a light's -Z is down already here)
    b = Builder()
    lambert_floor(b, rho)
    b.camera_looking_down(5.0, yfov=0.02)
    b.light({"translation": [0.0, 0.0, 2.0]}, type="spot", intensity=3.0, range=4.0,
            spot={"innerConeAngle": 0.3, "outerConeAngle": 0.6})
    path = os.path.join(tmp, "spot.gltf")
    b.write(path)
    img, _ = render(path, os.path.join(tmp, "spot.exr"), args.variant, common)
    window = max(0.0, min(1.0, 1 - (4.0 / 16.0) ** 2)) ** 2
    check("spot light centre", centre(img)[1], rho / math.pi * 3.0 / 4.0 * window)

    # Sphere lights (a radius in the light's extras, as the crate's exporter writes it): a
    # sphere of uniform radiance I / (pi r^2) lights a point that sees all of it exactly as a point
    # light of I candela at its centre does, E = I cos / d^2; the range window and the spot cone
    # are those of the centre. Half of it arrives through BSDF rays that hit the sphere, half
    # through light sampling (MIS), so a fault in either shows. The camera rays pass through the
    # spheres without seeing them.
    def sphere_light(name, radius, height, **light):
        b = Builder()
        lambert_floor(b, rho)
        b.camera_looking_down(6.0, yfov=0.02)
        node = {"translation": [0.0, 0.0, height]}
        if "rotation" in light:
            node["rotation"] = light.pop("rotation")
        b.light(node, extras={"bevy_path_tracer": {"radius": radius}}, **light)
        path = os.path.join(tmp, f"{name}.gltf")
        b.write(path)
        img, _ = render(path, os.path.join(tmp, f"{name}.exr"), args.variant,
                        ["--spp", "1024", "--size", "16x16", "--max-bounces", "1"])
        return centre(img)[1]

    window = max(0.0, min(1.0, 1 - (4.0 / 16.0) ** 2)) ** 2
    check("sphere point light (r 1 at 2 m) as a point light",
          sphere_light("sphere_point", 1.0, 2.0, type="point", intensity=3.0, range=4.0),
          rho / math.pi * 3.0 / 4.0 * window)
    tilt = 0.45  # between the inner (0.3) and outer (0.6) cone: the factor is the centre's
    cos_outer = math.cos(0.6)
    scale = 1.0 / (math.cos(0.3) - cos_outer)
    cone = min(1.0, max(0.0, math.cos(tilt) * scale - cos_outer * scale)) ** 2
    check("sphere spot light, cone factor of the centre",
          sphere_light("sphere_spot", 1.0, 2.0, type="spot", intensity=3.0, range=4.0,
                       spot={"innerConeAngle": 0.3, "outerConeAngle": 0.6},
                       rotation=[0.0, math.sin(tilt / 2), 0.0, math.cos(tilt / 2)]),
          rho / math.pi * 3.0 / 4.0 * window * cone)
    window = max(0.0, min(1.0, 1 - (4.0 / 100.0) ** 2)) ** 2
    check("inside a sphere light: a point light at its centre",
          sphere_light("sphere_inside", 3.0, 2.0, type="point", intensity=3.0, range=10.0),
          rho / math.pi * 3.0 / 4.0 * window)

    # unlit quad
    b = Builder()
    b.use("KHR_materials_unlit")
    m = b.material(pbrMetallicRoughness={"baseColorFactor": [0.25, 0.5, 1.0, 1]}, doubleSided=True,
                   extensions={"KHR_materials_unlit": {}})
    b.node(mesh=b.quad(50.0, m))
    b.camera_looking_down(5.0)
    path = os.path.join(tmp, "unlit.gltf")
    b.write(path)
    img, _ = render(path, os.path.join(tmp, "unlit.exr"), args.variant, common)
    exposure = 2.0 ** -9.7 / 1.2
    check("unlit = base / exposure", centre(img)[1], 0.5 / exposure, rel=1e-4)

    # -- everything at once ---------------------------------------------------------------
    b = Builder()
    checker = np.zeros((8, 8, 4), dtype=np.uint8)
    checker[..., 3] = 255
    checker[(np.add.outer(np.arange(8), np.arange(8)) % 2) == 0, :3] = [230, 200, 60]
    checker[(np.add.outer(np.arange(8), np.arange(8)) % 2) == 1, :3] = [40, 90, 200]
    alpha = checker.copy()
    alpha[..., 3] = np.where(np.arange(8)[None, :] < 4, 255, 30)
    mr = np.zeros((4, 4, 4), dtype=np.uint8)
    mr[..., 1] = np.linspace(20, 255, 4).astype(np.uint8)[None, :]
    mr[..., 2] = np.array([0, 255, 0, 255], dtype=np.uint8)[:, None]
    mr[..., 3] = 255
    t_checker = b.texture(b.image(checker, tmp), mag=9728)
    t_checker_lin = b.texture(b.image(checker, tmp))
    t_alpha = b.texture(b.image(alpha, tmp), wrap=33648)
    t_mr = b.texture(b.image(mr, tmp), wrap=33071)
    b.use("KHR_texture_transform")
    floor = b.material(pbrMetallicRoughness={"baseColorTexture": {"index": t_checker, "extensions": {
        "KHR_texture_transform": {"scale": [4, 4], "rotation": 0.3, "offset": [0.1, 0.2]}}},
        "metallicRoughnessTexture": {"index": t_mr}, "metallicFactor": 1.0, "roughnessFactor": 1.0},
        doubleSided=True)
    b.node(mesh=b.quad(3.0, floor))
    glass = b.material(pbrMetallicRoughness={"baseColorFactor": [1, 1, 1, 1], "roughnessFactor": 0.1,
                                             "metallicFactor": 0},
                       extensions={"KHR_materials_transmission": {"transmissionFactor": 1.0},
                                   "KHR_materials_ior": {"ior": 1.5},
                                   "KHR_materials_volume": {"thicknessFactor": 0.5, "attenuationColor": [0.5, 0.9, 0.6],
                                                            "attenuationDistance": 0.4}})
    b.node(mesh=b.sphere(0.5, glass), translation=[-1.0, 0.0, 0.6])
    thin = b.material(pbrMetallicRoughness={"baseColorFactor": [0.9, 0.95, 1, 1], "roughnessFactor": 0.0,
                                            "metallicFactor": 0}, doubleSided=True,
                      extensions={"KHR_materials_transmission": {"transmissionFactor": 1.0}})
    b.node(mesh=b.quad(0.4, thin), translation=[1.0, 1.0, 0.8], rotation=[0.2, 0, 0, 0.98])
    masked = b.material(pbrMetallicRoughness={"baseColorTexture": {"index": t_alpha}}, alphaMode="MASK",
                        alphaCutoff=0.5, doubleSided=True)
    b.node(mesh=b.quad(0.4, masked), translation=[0.0, -1.2, 0.5])
    blended = b.material(pbrMetallicRoughness={"baseColorFactor": [1, 0.2, 0.2, 0.4]}, alphaMode="BLEND",
                         doubleSided=True)
    b.node(mesh=b.quad(0.4, blended), translation=[1.2, -1.0, 0.7])
    one_sided = b.material(pbrMetallicRoughness={"baseColorFactor": [0.2, 1, 0.2, 1]})
    b.node(mesh=b.quad(0.3, one_sided), translation=[0.0, 1.2, 1.0], rotation=[1.0, 0, 0, 0.0])  # faces -Z
    b.node(mesh=b.sphere(0.3, one_sided), translation=[1.0, 0.0, 0.4], scale=[-1.0, 1.0, 1.0])  # mirrored
    emissive = b.material(pbrMetallicRoughness={"baseColorFactor": [0, 0, 0, 1]}, emissiveFactor=[1, 1, 1],
                          emissiveTexture={"index": t_checker_lin}, normalTexture={"index": t_checker_lin},
                          extensions={"KHR_materials_emissive_strength": {"emissiveStrength": 5.0}},
                          doubleSided=True)
    b.node(mesh=b.mesh([(-0.3, -0.3, 0), (0.3, -0.3, 0), (0, 0.3, 0)], None, [(0, 1), (1, 1), (0.5, 0)],
                       [0, 1, 2], emissive, extra_attrs={"COLOR_0": ([(1.0, 1.0, 1.0, 1.0)] * 3, 5126, "VEC4")}),
           translation=[-1.2, 1.2, 1.5])
    b.light({"translation": [0.5, 0.5, 3.0]}, type="point", intensity=20.0)
    b.light({"translation": [-0.5, -0.5, 3.0]}, type="spot", intensity=30.0, range=10.0,
            spot={"innerConeAngle": 0.2, "outerConeAngle": 0.5}, color=[1.0, 0.8, 0.6])
    b.light({"rotation": [0.3, 0.2, 0.0, 0.93]}, type="directional", intensity=2.0)
    b.doc.setdefault("cameras", []).append({"type": "perspective", "perspective": {"yfov": 0.9, "znear": 0.05}})
    # A camera up and to the side, looking at the origin (rotation about X by 35 degrees).
    a = math.radians(35.0)
    b.node(camera=0, translation=[0.0, -4.0, 5.5], rotation=[math.sin(a / 2), 0.0, 0.0, math.cos(a / 2)])
    path = os.path.join(tmp, "everything.gltf")
    b.write(path)
    img, log = render(path, os.path.join(tmp, "everything.exr"), args.variant,
                      ["--spp", "64", "--size", "48x32", "--max-bounces", "6", "--background", "0.05,0.05,0.1",
                       "--ambient", "0.2,0.2,0.2"])
    finite = bool(np.isfinite(img).all() and (img >= 0).all())
    print(f"{'ok  ' if finite else 'FAIL'} everything scene: finite and non-negative, mean {img.mean(axis=(0, 1))}")
    if not finite:
        failures.append("everything finite")
    for needle in ("no TANGENT; tangents from UV derivatives", "vertex colours COLOR_0 ignored"):
        ok = needle in log
        print(f"{'ok  ' if ok else 'FAIL'} warning names: {needle}")
        if not ok:
            failures.append(needle)

    if args.keep:
        print(f"scenes and images in {tmp}")
    else:
        import shutil
        shutil.rmtree(tmp, ignore_errors=True)
    if failures:
        print(f"{len(failures)} check(s) failed: {failures}")
        sys.exit(1)
    print("all checks passed")


if __name__ == "__main__":
    main()
