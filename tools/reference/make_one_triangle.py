#!/usr/bin/env python3
"""Writes tests/fixtures/reference/one_triangle.gltf: one emissive triangle in the upper left of
the view of one perspective camera, no lights.

    python tools/reference/make_one_triangle.py [--out tests/fixtures/reference/one_triangle.gltf]

- Camera node "camera": translation (0.5, 0.25, 4), no rotation (looks down -Z, +Y up),
  perspective yfov = 0.6 rad, znear = 0.1, no zfar, aspectRatio 1 (ignored: Bevy takes the
  aspect from the render target).
- Triangle in the plane z = 0 with vertices (-0.5, 0.4), (0.3, 1.2), (-0.6, 1.3), wound
  counter-clockwise as seen from the camera (its front faces the camera), normals +Z, one
  material: base colour black, metallic 0, roughness 1, emissive (1, 0.5, 0.25) with
  KHR_materials_emissive_strength 2 (radiance (2, 1, 0.5) nits, different in each channel so
  that a channel swap shows), double-sided.
- At max_bounces 0 with a black background the image is that radiance times each pixel's
  coverage of the triangle and black elsewhere. In a 64 x 64 image the triangle lies in the
  upper-left quadrant, touching no edge, and is not symmetric under any flip.
"""

import argparse
import base64
import json
import os
import struct

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_OUT = os.path.join(HERE, "..", "..", "tests", "fixtures", "reference", "one_triangle.gltf")


def build():
    positions = [(-0.5, 0.4, 0.0), (0.3, 1.2, 0.0), (-0.6, 1.3, 0.0)]
    normals = [(0.0, 0.0, 1.0)] * 3
    indices = [0, 1, 2]
    pos_bytes = b"".join(struct.pack("<3f", *p) for p in positions)
    nrm_bytes = b"".join(struct.pack("<3f", *n) for n in normals)
    idx_bytes = struct.pack("<3H", *indices) + b"\x00\x00"  # padded to 4 bytes
    blob = pos_bytes + nrm_bytes + idx_bytes
    xs = [p[0] for p in positions]
    ys = [p[1] for p in positions]
    zs = [p[2] for p in positions]
    doc = {
        "asset": {"version": "2.0", "generator": "bevy_path_tracer tools/reference/make_one_triangle.py"},
        "extensionsUsed": ["KHR_materials_emissive_strength"],
        "scene": 0,
        "scenes": [{"name": "one_triangle", "nodes": [0, 1]}],
        "nodes": [
            {"name": "camera", "camera": 0, "translation": [0.5, 0.25, 4.0]},
            {"name": "triangle", "mesh": 0},
        ],
        "cameras": [{"type": "perspective", "perspective": {"yfov": 0.6, "znear": 0.1, "aspectRatio": 1.0}}],
        "meshes": [{"name": "triangle", "primitives": [{
            "attributes": {"POSITION": 0, "NORMAL": 1}, "indices": 2, "material": 0, "mode": 4}]}],
        "materials": [{
            "name": "emitter",
            "doubleSided": True,
            "pbrMetallicRoughness": {"baseColorFactor": [0.0, 0.0, 0.0, 1.0], "metallicFactor": 0.0,
                                     "roughnessFactor": 1.0},
            "emissiveFactor": [1.0, 0.5, 0.25],
            "extensions": {"KHR_materials_emissive_strength": {"emissiveStrength": 2.0}},
        }],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
             "min": [min(xs), min(ys), min(zs)], "max": [max(xs), max(ys), max(zs)]},
            {"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5123, "count": 3, "type": "SCALAR"},
        ],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(pos_bytes), "target": 34962},
            {"buffer": 0, "byteOffset": len(pos_bytes), "byteLength": len(nrm_bytes), "target": 34962},
            {"buffer": 0, "byteOffset": len(pos_bytes) + len(nrm_bytes), "byteLength": 6, "target": 34963},
        ],
        "buffers": [{"byteLength": len(blob),
                     "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode("ascii")}],
    }
    return doc


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=DEFAULT_OUT)
    args = ap.parse_args()
    out = os.path.abspath(args.out)
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as f:
        json.dump(build(), f, indent=2)
        f.write("\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
