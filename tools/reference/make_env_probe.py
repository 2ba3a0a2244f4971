#!/usr/bin/env python3
"""Writes tests/fixtures/reference/env_probe.gltf: a scene lit only by an environment map (no
lights, no emission), for `reference.py --env` against the tracer's `PathTracedEnvironment`;
with `--sun`, sun_probe.gltf: the same scene lit only by a directional light with a sun disc.

    python tools/reference/make_env_probe.py [--sun] [--out FILE.gltf]

- Camera node "camera" at (0, 1.2, 4), pitched down by 0.25 rad, yfov 0.9 rad: the upper part
  of the view is the environment's horizon band and sky, the lower part the floor.
- A floor quad 40 x 40 at y = 0, normals +Y, white rough dielectric (base colour 0.8, roughness
  1): lit by the whole upper hemisphere, the environment's sun included, and shadowed by
- a standing quad 1.6 x 1.2 at z = 0, x in [-1.2, 0.4], facing +Z, a rough metal (base colour
  (0.9, 0.6, 0.3), metallic 1, roughness 0.3): it reflects the environment behind the camera
  and casts a shadow where the sun stands.
Both are double-sided, so nothing depends on which way their windings face.
- With --sun: a KHR_lights_punctual directional light of 4 lux, white, shining along
  normalize(0.3, -0.7, 0.6) (from behind and above the quad, so its shadow falls towards the
  camera), with a sun disc of angular diameter 0.15 rad in the light's extras
  ({"bevy_path_tracer": {"sun_disc_angular_diameter": 0.15}}, as src/export/lights.rs writes it): the
  shadow's penumbra is some pixels wide.
"""

import argparse
import base64
import json
import math
import os
import struct

HERE = os.path.dirname(os.path.abspath(__file__))
FIXTURES = os.path.join(HERE, "..", "..", "tests", "fixtures", "reference")


def quad(corners, normal):
    """Positions, normals and two counter-clockwise triangles of a quad."""
    return corners, [normal] * 4, [0, 1, 2, 0, 2, 3]


def rotation_from_minus_z(f):
    """The unit quaternion (x, y, z, w) that turns -Z into the unit vector f."""
    a = (0.0, 0.0, -1.0)
    c = (a[1] * f[2] - a[2] * f[1], a[2] * f[0] - a[0] * f[2], a[0] * f[1] - a[1] * f[0])
    w = 1.0 + sum(x * y for x, y in zip(a, f))
    n = math.sqrt(w * w + sum(x * x for x in c))
    return [c[0] / n, c[1] / n, c[2] / n, w / n]


def build(sun=False):
    floor = quad([(-20.0, 0.0, 20.0), (20.0, 0.0, 20.0), (20.0, 0.0, -20.0), (-20.0, 0.0, -20.0)],
                 (0.0, 1.0, 0.0))
    wall = quad([(-1.2, 0.0, 0.0), (0.4, 0.0, 0.0), (0.4, 1.2, 0.0), (-1.2, 1.2, 0.0)],
                (0.0, 0.0, 1.0))
    blob = b""
    accessors, views, meshes = [], [], []
    for m, (positions, normals, indices) in enumerate((floor, wall)):
        first = len(accessors)
        for data, kind in ((positions, "VEC3"), (normals, "VEC3")):
            chunk = b"".join(struct.pack("<3f", *v) for v in data)
            views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(chunk), "target": 34962})
            acc = {"bufferView": len(views) - 1, "componentType": 5126, "count": len(data), "type": kind}
            if kind == "VEC3" and data is positions:
                acc["min"] = [min(p[k] for p in data) for k in range(3)]
                acc["max"] = [max(p[k] for p in data) for k in range(3)]
            accessors.append(acc)
            blob += chunk
        chunk = struct.pack(f"<{len(indices)}H", *indices)
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(chunk), "target": 34963})
        accessors.append({"bufferView": len(views) - 1, "componentType": 5123, "count": len(indices),
                          "type": "SCALAR"})
        blob += chunk + b"\x00" * (-len(chunk) % 4)
        meshes.append({"name": ("floor", "wall")[m], "primitives": [{
            "attributes": {"POSITION": first, "NORMAL": first + 1}, "indices": first + 2,
            "material": m, "mode": 4}]})
    pitch = -0.25
    doc = {
        "asset": {"version": "2.0", "generator": "bevy_path_tracer tools/reference/make_env_probe.py"},
        "scene": 0,
        "scenes": [{"name": "env_probe", "nodes": [0, 1, 2]}],
        "nodes": [
            {"name": "camera", "camera": 0, "translation": [0.0, 1.2, 4.0],
             "rotation": [math.sin(pitch / 2), 0.0, 0.0, math.cos(pitch / 2)]},
            {"name": "floor", "mesh": 0},
            {"name": "wall", "mesh": 1},
        ],
        "cameras": [{"type": "perspective", "perspective": {"yfov": 0.9, "znear": 0.05, "aspectRatio": 1.5}}],
        "meshes": meshes,
        "materials": [
            {"name": "floor", "doubleSided": True,
             "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.8, 0.8, 1.0], "metallicFactor": 0.0,
                                      "roughnessFactor": 1.0}},
            {"name": "wall", "doubleSided": True,
             "pbrMetallicRoughness": {"baseColorFactor": [0.9, 0.6, 0.3, 1.0], "metallicFactor": 1.0,
                                      "roughnessFactor": 0.3}},
        ],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": len(blob),
                     "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode("ascii")}],
    }
    if sun:
        f = (0.3, -0.7, 0.6)
        n = math.sqrt(sum(x * x for x in f))
        f = tuple(x / n for x in f)
        doc["extensionsUsed"] = ["KHR_lights_punctual"]
        doc["extensions"] = {"KHR_lights_punctual": {"lights": [{
            "type": "directional", "color": [1.0, 1.0, 1.0], "intensity": 4.0, "name": "sun",
            "extras": {"bevy_path_tracer": {"sun_disc_angular_diameter": 0.15}}}]}}
        doc["nodes"].append({"name": "sun", "rotation": rotation_from_minus_z(f),
                             "extensions": {"KHR_lights_punctual": {"light": 0}}})
        doc["scenes"][0]["nodes"].append(3)
        doc["scenes"][0]["name"] = "sun_probe"
    return doc


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sun", action="store_true", help="the sun-disc variant, sun_probe.gltf")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    out = os.path.abspath(args.out or os.path.join(FIXTURES, "sun_probe.gltf" if args.sun else "env_probe.gltf"))
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as f:
        json.dump(build(args.sun), f, indent=2)
        f.write("\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
