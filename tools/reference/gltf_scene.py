"""A glTF 2.0 reader (JSON + binary buffers, .gltf and .glb) that converts a scene the way Bevy
0.19's glTF loader (bevy_gltf 0.19.1, with bevy_pbr's StandardMaterial conversion) does and then
the way bevy_path_tracer extracts it (src/scene/material.rs, src/scene/lights/punctual.rs).

Pure numpy; no Mitsuba here. Every glTF feature this reader does not reproduce is named in a
warning (`Scene.warnings`), never dropped silently.
"""

import base64
import json
import math
import os
import struct
import sys
import tempfile

import numpy as np

COMPONENT = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}

# glTF sampler enums
WRAP = {33071: "clamp", 33648: "mirror", 10497: "repeat"}
NEAREST = 9728

# Extensions whose effect this reader reproduces (as Bevy + the tracer apply them).
HANDLED_EXTENSIONS = {
    "KHR_materials_emissive_strength",
    "KHR_materials_transmission",
    "KHR_materials_ior",
    "KHR_materials_volume",
    "KHR_materials_specular",
    "KHR_materials_unlit",
    "KHR_texture_transform",
    "KHR_lights_punctual",
    "KHR_mesh_quantization",
}

# Where bevy_path_tracer's exporter keeps what glTF has no field for (src/scene/gltf_extras.rs EXTRAS_KEY):
# a light's {"extras": {"bevy_path_tracer": {"radius": r}}} makes it a sphere light.
EXTRAS_KEY = "bevy_path_tracer"

# Extensions Bevy's loader reads into StandardMaterial fields that the tracer ignores (it warns).
TRACER_IGNORES = {
    "KHR_materials_clearcoat": "clearcoat",
    "KHR_materials_anisotropy": "anisotropy",
}


def srgb_to_linear(v):
    """bevy_color's Srgba::gamma_function (exact sRGB decode), for one float."""
    if v <= 0.0:
        return v
    if v <= 0.04045:
        return v / 12.92
    return ((v + 0.055) / 1.055) ** 2.4


def quat_to_matrix(q):
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n > 0:
        x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def node_matrix(node):
    if "matrix" in node:
        return np.array(node["matrix"], dtype=np.float64).reshape(4, 4).T  # column-major
    m = np.eye(4)
    s = node.get("scale", [1, 1, 1])
    r = node.get("rotation", [0, 0, 0, 1])
    t = node.get("translation", [0, 0, 0])
    m[:3, :3] = quat_to_matrix(r) @ np.diag(s)
    m[:3, 3] = t
    return m


class Primitive:
    def __init__(self):
        self.name = ""
        self.positions = None  # (n, 3) world space, float64
        self.normals = None  # (n, 3) world space or None (flat)
        self.uvs = None  # (n, 2)
        self.tangents = None  # (n, 4) world-space xyz, bitangent sign in w, or None
        self.indices = None  # (m, 3) uint32, wound so that the cross product is the outside
        self.material = None  # index into Scene.materials


class Light:
    def __init__(self):
        self.name = ""
        self.kind = "point"  # point | spot | directional
        self.position = np.zeros(3)
        self.direction = np.array([0.0, 0.0, -1.0])  # the light's forward (-Z of its node)
        self.intensity = np.zeros(3)  # point/spot: candela per channel; directional: lux
        self.inverse_range_squared = 0.0
        self.radius = 0.0
        # Directional: 1 - cos of the sun disc's angular radius (SunDisc), 0 for a delta light.
        self.one_minus_cos = 0.0
        self.spot_scale = 0.0
        self.spot_offset = 0.0


class Camera:
    def __init__(self):
        self.name = ""
        self.world = np.eye(4)  # rotation + translation, scale removed
        self.yfov = math.radians(45.0)
        self.znear = 0.1
        self.fallback = False


class Material:
    """The fields of bevy_bsdf.MaterialParams, in numpy/Python, plus texture descriptors."""

    def __init__(self):
        self.name = ""
        self.base_color = [1.0, 1.0, 1.0, 1.0]
        self.base_color_texture = None  # (texture index, srgb=True)
        self.emissive = [0.0, 0.0, 0.0]
        self.emissive_texture = None
        self.perceptual_roughness = 0.5
        self.metallic = 0.0
        self.metallic_roughness_texture = None
        self.f0_dielectric = [0.04, 0.04, 0.04]
        self.specular_transmission = 0.0
        self.diffuse_transmission = 0.0
        self.ior = 1.5
        self.thickness = 0.0
        self.absorption = [0.0, 0.0, 0.0]
        self.unlit = False
        self.alpha_mode = "opaque"
        self.alpha_cutoff = 0.5
        self.cull = 1  # 0 none, 1 back, 2 front
        self.uv_transform = (1.0, 0.0, 0.0, 1.0)
        self.uv_offset = (0.0, 0.0)
        self.normal_map_texture = None  # texture index (linear)
        self.flip_normal_map_y = False


class Scene:
    def __init__(self):
        self.primitives = []
        self.materials = []
        self.textures = {}  # texture index -> dict(texels=(h, w, 4) f32 linear, wrap_u, wrap_v, nearest)
        self.lights = []
        self.cameras = []
        self.warnings = []
        self.notes = []
        self.bounds = (np.zeros(3), np.zeros(3))

    def warn(self, msg):
        if msg not in self.warnings:
            self.warnings.append(msg)
            print(f"warning: {msg}", file=sys.stderr)


def _unit(v, default):
    v = float(v) if v is not None else default
    if not math.isfinite(v):
        v = default
    return min(max(v, 0.0), 1.0)


class GltfReader:
    def __init__(self, path):
        self.path = path
        self.dir = os.path.dirname(os.path.abspath(path))
        with open(path, "rb") as f:
            data = f.read()
        self.bin_chunk = None
        if data[:4] == b"glTF":
            _, version, length = struct.unpack_from("<III", data, 0)
            if version != 2:
                raise ValueError(f"{path}: glTF version {version} is not 2")
            offset = 12
            doc = None
            while offset < length:
                chunk_len, chunk_type = struct.unpack_from("<II", data, offset)
                body = data[offset + 8: offset + 8 + chunk_len]
                if chunk_type == 0x4E4F534A:
                    doc = json.loads(body.decode("utf-8"))
                elif chunk_type == 0x004E4942:
                    self.bin_chunk = body
                offset += 8 + chunk_len
            self.doc = doc
        else:
            self.doc = json.loads(data.decode("utf-8"))
        self.buffers = {}

    def buffer(self, i):
        if i not in self.buffers:
            b = self.doc["buffers"][i]
            uri = b.get("uri")
            if uri is None:
                data = self.bin_chunk
            elif uri.startswith("data:"):
                data = base64.b64decode(uri.split(",", 1)[1])
            else:
                from urllib.parse import unquote
                with open(os.path.join(self.dir, unquote(uri)), "rb") as f:
                    data = f.read()
            self.buffers[i] = data
        return self.buffers[i]

    def buffer_view(self, i):
        bv = self.doc["bufferViews"][i]
        if "extensions" in bv:
            raise ValueError(f"bufferView {i} uses {list(bv['extensions'])} (compressed buffers are not supported)")
        data = self.buffer(bv["buffer"])
        off = bv.get("byteOffset", 0)
        return data[off: off + bv["byteLength"]], bv.get("byteStride")

    def accessor(self, i, normalize=True):
        """Float64 (or integer for indices) array (count, width); normalized ints in [0, 1]/[-1, 1]."""
        a = self.doc["accessors"][i]
        dt = np.dtype(COMPONENT[a["componentType"]])
        width = WIDTH[a["type"]]
        count = a["count"]
        if "bufferView" in a:
            data, stride = self.buffer_view(a["bufferView"])
            off = a.get("byteOffset", 0)
            elem = dt.itemsize * width
            stride = stride or elem
            raw = np.frombuffer(data, dtype=np.uint8, count=stride * (count - 1) + elem if count else 0, offset=off)
            if stride == elem:
                arr = np.frombuffer(raw.tobytes(), dtype=dt).reshape(count, width)
            else:
                rows = np.lib.stride_tricks.as_strided(raw, shape=(count, elem), strides=(stride, 1))
                arr = np.frombuffer(np.ascontiguousarray(rows).tobytes(), dtype=dt).reshape(count, width)
            arr = arr.copy()
        else:
            arr = np.zeros((count, width), dtype=dt)
        if "sparse" in a:
            sp = a["sparse"]
            n = sp["count"]
            idata, _ = self.buffer_view(sp["indices"]["bufferView"])
            idx = np.frombuffer(idata, dtype=COMPONENT[sp["indices"]["componentType"]], count=n,
                                offset=sp["indices"].get("byteOffset", 0))
            vdata, _ = self.buffer_view(sp["values"]["bufferView"])
            vals = np.frombuffer(vdata, dtype=dt, count=n * width,
                                 offset=sp["values"].get("byteOffset", 0)).reshape(n, width)
            arr[idx.astype(np.int64)] = vals
        if dt == np.float32:
            return arr.astype(np.float64)
        if a.get("normalized", False) and normalize:
            info = np.iinfo(dt)
            if info.min < 0:
                return np.maximum(arr.astype(np.float64) / info.max, -1.0)
            return arr.astype(np.float64) / info.max
        return arr


def _decode_image(reader, scene, image_index):
    """(h, w, 4) raw values in [0, 1] and the bit depth, decoded by Mitsuba's Bitmap reader."""
    import mitsuba as mi  # a variant is set by the caller

    img = reader.doc["images"][image_index]
    if "bufferView" in img:
        data, _ = reader.buffer_view(img["bufferView"])
        suffix = {"image/png": ".png", "image/jpeg": ".jpg"}.get(img.get("mimeType"), ".png")
    else:
        uri = img["uri"]
        if uri.startswith("data:"):
            header, b64 = uri.split(",", 1)
            data = base64.b64decode(b64)
            suffix = ".jpg" if "jpeg" in header else ".png"
        else:
            from urllib.parse import unquote
            path = os.path.join(reader.dir, unquote(uri))
            with open(path, "rb") as f:
                data = f.read()
            suffix = os.path.splitext(path)[1] or ".png"
    with tempfile.NamedTemporaryFile(suffix=suffix) as tmp:
        tmp.write(data)
        tmp.flush()
        bmp = mi.Bitmap(tmp.name)
    arr = np.array(bmp)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.dtype == np.uint8:
        bits = 8
        v = arr.astype(np.float64) / 255.0
    elif arr.dtype == np.uint16:
        bits = 16
        v = arr.astype(np.float64) / 65535.0
    else:
        bits = 32
        v = np.clip(arr.astype(np.float64), 0, 1)
    c = v.shape[2]
    if c == 1:
        v = np.concatenate([v, v, v, np.ones_like(v)], axis=2)
    elif c == 2:
        v = np.concatenate([v[:, :, :1]] * 3 + [v[:, :, 1:2]], axis=2)
    elif c == 3:
        v = np.concatenate([v, np.ones_like(v[:, :, :1])], axis=2)
    return v, bits


def load(path, exposure=1.0):
    reader = GltfReader(path)
    doc = reader.doc
    scene = Scene()

    used = set(doc.get("extensionsUsed", []))
    required = set(doc.get("extensionsRequired", []))
    for ext in sorted(used - HANDLED_EXTENSIONS - set(TRACER_IGNORES)):
        scene.warn(f"glTF extension {ext} is not supported by the reference renderer and is ignored"
                   + (" (it is required by the file)" if ext in required else ""))

    # -- textures: which are linear (Bevy's get_linear_textures) -----------------------
    linear = set()
    for m in doc.get("materials", []):
        pbr = m.get("pbrMetallicRoughness", {})
        for info in (pbr.get("metallicRoughnessTexture"), m.get("normalTexture"), m.get("occlusionTexture")):
            if info is not None:
                linear.add(info["index"])
        ext = m.get("extensions", {})
        aniso = ext.get("KHR_materials_anisotropy", {}).get("anisotropyTexture")
        if aniso is not None:
            linear.add(aniso["index"])
        # Clearcoat maps are linear only with Bevy's pbr_multi_layer_material_textures feature,
        # which this crate does not enable; the tracer ignores clearcoat anyway.

    def texture(info, slot):
        """A texture reference for a textureInfo, loading the image once."""
        if info is None:
            return None
        ti = info["index"]
        if info.get("texCoord", 0) != 0:
            scene.warn(f"{slot} texture uses TEXCOORD_{info['texCoord']}: read with TEXCOORD_0, "
                       "as the tracer does (UvChannel::Uv1 is not supported)")
        if ti not in scene.textures:
            t = doc["textures"][ti]
            src = t.get("source")
            if src is None:
                scene.warn(f"texture {ti} has no PNG/JPEG source ({list(t.get('extensions', {}))}): traced as white")
                scene.textures[ti] = None
                return None
            texels, bits = _decode_image(reader, scene, src)
            srgb = ti not in linear
            if bits == 8:
                v = texels.astype(np.float32)
                if srgb:
                    from bevy_bsdf import srgb_to_linear_np
                    v[:, :, :3] = srgb_to_linear_np(v[:, :, :3])
            else:
                # Bevy keeps 16-bit PNGs as Rgba16Unorm (no sRGB form); the tracer converts them
                # texel by texel to linear values and quantises them to 8 bits.
                scene.warn(f"texture {ti} is a {bits}-bit image: read as linear values quantised to "
                           "8 bits, as the tracer converts non-8-bit formats")
                v = (np.floor(np.clip(texels, 0, 1) * 255.0 + 0.5) / 255.0).astype(np.float32)
            sampler = doc.get("samplers", [])[t["sampler"]] if "sampler" in t else {}
            scene.textures[ti] = dict(
                texels=v,
                wrap_u=WRAP.get(sampler.get("wrapS", 10497), "repeat"),
                wrap_v=WRAP.get(sampler.get("wrapT", 10497), "repeat"),
                nearest=sampler.get("magFilter") == NEAREST,
                srgb=srgb,
            )
        return ti if scene.textures[ti] is not None else None

    def texture_transform(info):
        ext = (info or {}).get("extensions", {}).get("KHR_texture_transform")
        if ext is None:
            return (1.0, 0.0, 0.0, 1.0), (0.0, 0.0)
        if "texCoord" in ext:
            scene.warn("KHR_texture_transform texCoord override is ignored (Bevy ignores it)")
        sx, sy = ext.get("scale", [1.0, 1.0])
        rot = -float(ext.get("rotation", 0.0))  # Affine2::from_scale_angle_translation(scale, -rotation, offset)
        ox, oy = ext.get("offset", [0.0, 0.0])
        c, s = math.cos(rot), math.sin(rot)
        return (c * sx, s * sx, -s * sy, c * sy), (float(ox), float(oy))

    # -- materials --------------------------------------------------------------------
    def convert_material(m, inverted):
        out = Material()
        out.name = m.get("name", "")
        pbr = m.get("pbrMetallicRoughness", {})
        ext = m.get("extensions", {})
        bc = pbr.get("baseColorFactor", [1, 1, 1, 1])
        out.base_color = [_unit(c, 1.0) for c in bc]
        out.base_color_texture = texture(pbr.get("baseColorTexture"), "base colour")
        out.uv_transform, out.uv_offset = texture_transform(pbr.get("baseColorTexture"))
        for slot, info in (("metallic/roughness", pbr.get("metallicRoughnessTexture")),
                           ("emissive", m.get("emissiveTexture"))):
            if info is not None and texture_transform(info) != texture_transform(pbr.get("baseColorTexture")):
                scene.warn(f"material {out.name!r}: the {slot} texture's KHR_texture_transform differs from "
                           "the base colour's; Bevy (and so this reference) applies the base colour's to all")
        out.perceptual_roughness = _unit(pbr.get("roughnessFactor", 1.0), 0.5)
        out.metallic = _unit(pbr.get("metallicFactor", 1.0), 0.0)
        out.metallic_roughness_texture = texture(pbr.get("metallicRoughnessTexture"), "metallic/roughness")
        strength = ext.get("KHR_materials_emissive_strength", {}).get("emissiveStrength", 1.0)
        out.emissive = [max(float(e) * float(strength), 0.0) if math.isfinite(float(e) * float(strength)) else 0.0
                        for e in m.get("emissiveFactor", [0, 0, 0])]
        out.emissive_texture = texture(m.get("emissiveTexture"), "emissive")
        if "normalTexture" in m:
            info = m["normalTexture"]
            out.normal_map_texture = texture(info, "normal map")
            if float(info.get("scale", 1.0)) != 1.0:
                scene.warn(f"material {out.name!r}: normalTexture.scale {info['scale']} ignored (Bevy ignores it)")
        if "occlusionTexture" in m:
            scene.notes.append(f"material {out.name!r}: occlusion texture ignored (as the tracer ignores it)")
        tr = ext.get("KHR_materials_transmission")
        if tr is not None:
            out.specular_transmission = _unit(tr.get("transmissionFactor", 0.0), 0.0)
            if "transmissionTexture" in tr:
                scene.warn(f"material {out.name!r}: transmissionTexture ignored (the tracer does not support it)")
        ior = float(ext.get("KHR_materials_ior", {}).get("ior", 1.5))
        out.ior = ior if (math.isfinite(ior) and ior > 0.0) else 1.5
        vol = ext.get("KHR_materials_volume")
        if vol is not None:
            t = float(vol.get("thicknessFactor", 0.0))
            out.thickness = max(t, 0.0) if math.isfinite(t) else 0.0
            if "thicknessTexture" in vol:
                scene.warn(f"material {out.name!r}: thicknessTexture ignored (the tracer does not support it)")
            dist = float(vol.get("attenuationDistance", float("inf")))
            col = vol.get("attenuationColor", [1, 1, 1])
            if math.isfinite(dist) and dist > 0.0:
                out.absorption = [-math.log(max(_unit(c, 1.0), 1e-6)) / dist for c in col]
        spec = ext.get("KHR_materials_specular")
        reflectance = 0.5
        tint = [1.0, 1.0, 1.0]
        if spec is not None:
            reflectance = _unit(float(spec.get("specularFactor", 1.0)) * 0.5, 0.5)
            tint = [float(c) for c in spec.get("specularColorFactor", [1, 1, 1])]
            for k in ("specularTexture", "specularColorTexture"):
                if k in spec:
                    scene.warn(f"material {out.name!r}: {k} ignored (the tracer does not support it)")
        out.f0_dielectric = [0.16 * (_unit(c, 1.0) * reflectance) ** 2 for c in tint]
        out.unlit = "KHR_materials_unlit" in ext
        mode = m.get("alphaMode", "OPAQUE")
        out.alpha_mode = {"OPAQUE": "opaque", "MASK": "mask", "BLEND": "blend"}.get(mode, "opaque")
        out.alpha_cutoff = _unit(m.get("alphaCutoff", 0.5), 0.5)
        # Culling is relative to the object-space winding, which `add_primitive` keeps as the
        # front even under a mirroring node. Bevy gives mirrored nodes Face::Front, and its GPU
        # winding test sees the mirrored (screen-space) winding, so raster culls object-space
        # back faces in every case; that is what this reference does. (The tracer applies
        # Face::Front to the object-space winding, which culls the other side: see README.md.)
        out.cull = 0 if m.get("doubleSided", False) else 1
        for e, field in TRACER_IGNORES.items():
            if e in ext:
                scene.warn(f"material {out.name!r}: {e} ({field}) ignored, as the tracer ignores it")
        for e in ext:
            if e not in HANDLED_EXTENSIONS and e not in TRACER_IGNORES:
                scene.warn(f"material {out.name!r}: extension {e} ignored (Bevy's loader does not read it)")
        return out

    material_cache = {}

    def material_index(gltf_index, inverted):
        key = (gltf_index, inverted)
        if key not in material_cache:
            if gltf_index is None:
                mat = Material()  # GltfMaterial::default(): white, roughness 0.5, metallic 0, cull back
                mat.name = "DefaultMaterial"
                mat.cull = 1
            else:
                mat = convert_material(doc["materials"][gltf_index], inverted)
            material_cache[key] = len(scene.materials)
            scene.materials.append(mat)
        return material_cache[key]

    lights_ext = doc.get("extensions", {}).get("KHR_lights_punctual", {}).get("lights", [])

    # -- nodes --------------------------------------------------------------------------
    def visit(ni, parent, visited):
        if ni in visited:
            raise ValueError(f"node {ni} is part of a cycle")
        visited = visited | {ni}
        node = doc["nodes"][ni]
        world = parent @ node_matrix(node)
        lin = world[:3, :3]
        inverted = np.linalg.det(lin) < 0.0
        if "skin" in node:
            scene.warn(f"node {ni}: skinning ignored; the mesh is rendered in its bind pose")
        if "weights" in node or "mesh" in node and "weights" in doc["meshes"][node["mesh"]]:
            scene.warn(f"node {ni}: morph target weights ignored; the base mesh is rendered")
        if "camera" in node:
            cam = doc["cameras"][node["camera"]]
            c = Camera()
            c.name = node.get("name", f"node {ni}")
            if cam.get("type") == "perspective":
                p = cam["perspective"]
                c.yfov = float(p["yfov"])
                c.znear = float(p.get("znear", 0.1))
                scale = np.linalg.norm(lin, axis=0)
                if np.any(np.abs(scale - 1.0) > 1e-4):
                    scene.warn(f"camera {c.name!r}: node scale {scale} removed (the view is taken from "
                               "its rotation and translation)")
                w = np.eye(4)
                w[:3, :3] = lin / np.where(scale > 0, scale, 1.0)
                w[:3, 3] = world[:3, 3]
                c.world = w
                scene.cameras.append(c)
            else:
                scene.warn(f"camera {c.name!r}: {cam.get('type')} projection not supported; skipped")
        if "extensions" in node and "KHR_lights_punctual" in node["extensions"]:
            li = node["extensions"]["KHR_lights_punctual"]["light"]
            scene.lights.append(convert_light(lights_ext[li], world, node.get("name", f"node {ni}")))
        if "mesh" in node:
            mesh = doc["meshes"][node["mesh"]]
            for pi, prim in enumerate(mesh.get("primitives", [])):
                add_primitive(mesh, pi, prim, world, inverted)
        for ci in node.get("children", []):
            visit(ci, world, visited)

    def convert_light(light, world, name):
        out = Light()
        out.name = light.get("name", name)
        out.kind = light["type"]
        out.position = world[:3, 3].copy()
        fwd = -world[:3, 2]
        n = np.linalg.norm(fwd)
        out.direction = fwd / n if n > 0 else np.array([0.0, 0.0, -1.0])
        # Bevy: Color::srgb_from_array(light.color) -- the (linear, per glTF) colour is decoded
        # as if it were sRGB; then the tracer's rgb() takes color.to_linear() * scale.
        color = np.array([srgb_to_linear(float(c)) for c in light.get("color", [1, 1, 1])])
        intensity = float(light.get("intensity", 1.0))
        rng = light.get("range")
        if out.kind == "directional":
            # DirectionalLight { illuminance: intensity } -> intensity in lux, towards back().
            out.intensity = np.maximum(color * intensity, 0.0)
            # The crate's exporter keeps a SunDisc's angular diameter in the light's extras, and
            # its glTF loading puts it back (src/scene_file.rs apply_gltf_light_extras).
            extras = light.get("extras")
            mine = extras.get(EXTRAS_KEY) if isinstance(extras, dict) else None
            angle = mine.get("sun_disc_angular_diameter") if isinstance(mine, dict) else None
            if isinstance(angle, (int, float)) and math.isfinite(angle) and 0.0 <= angle <= math.pi:
                # As src/scene/lights/punctual.rs directional_light: 1 - cos(a/2) = 2 sin^2(a/4).
                out.one_minus_cos = float(np.float32(2.0 * math.sin(float(np.float32(angle)) / 4.0) ** 2))
            elif mine is not None:
                scene.warn(f"light {out.name!r}: extras {EXTRAS_KEY!r} without a valid sun disc ignored")
        else:
            # PointLight/SpotLight { intensity: I * 4 pi lumens } -> tracer: lumens / 4 pi candela.
            lumens = np.float32(intensity * np.float32(math.pi) * 4.0)
            cd = float(lumens / (4.0 * np.float32(math.pi)))
            out.intensity = np.maximum(color * cd, 0.0)
            r = float(rng) if rng is not None else 20.0  # Bevy: range.unwrap_or(20.0)
            out.inverse_range_squared = 1.0 / (r * r) if (r > 0 and math.isfinite(r)) else 0.0
            if out.kind == "spot":
                spot = light.get("spot", {})
                inner = float(spot.get("innerConeAngle", 0.0))
                outer = float(spot.get("outerConeAngle", math.pi / 4.0))
                cos_outer = math.cos(outer)
                scale = 1.0 / max(math.cos(inner) - cos_outer, 1e-4)
                out.spot_scale = scale
                out.spot_offset = -cos_outer * scale
                # Bevy 0.19's loader sets SpotLight::radius = range.unwrap_or(0). Past the range
                # the window is 0, so a sphere of that radius never lights anything, and inside it
                # the tracer treats the light as its centre: a point light in effect.
                out.radius = float(rng) if rng is not None else 0.0
            # The crate's exporter keeps a sphere light's radius in the light's extras, and its
            # glTF loading puts it back (src/scene_file.rs apply_gltf_light_extras).
            extras = light.get("extras")
            mine = extras.get(EXTRAS_KEY) if isinstance(extras, dict) else None
            radius = mine.get("radius") if isinstance(mine, dict) else None
            if isinstance(radius, (int, float)) and math.isfinite(radius) and radius >= 0:
                out.radius = float(np.float32(radius))
            elif mine is not None:
                scene.warn(f"light {out.name!r}: extras {EXTRAS_KEY!r} without a valid radius ignored")
        return out

    def add_primitive(mesh, pi, prim, world, inverted):
        name = f"{mesh.get('name', 'mesh')}[{pi}]"
        mode = prim.get("mode", 4)
        if mode != 4:
            scene.warn(f"primitive {name}: mode {mode} is not a triangle list; skipped (as the tracer skips it)")
            return
        attrs = prim.get("attributes", {})
        if "POSITION" not in attrs:
            scene.warn(f"primitive {name}: no POSITION; skipped")
            return
        if "extensions" in prim:
            scene.warn(f"primitive {name}: extensions {list(prim['extensions'])} not supported; skipped")
            return
        pos = reader.accessor(attrs["POSITION"])
        n_v = len(pos)
        if "indices" in prim:
            idx = reader.accessor(prim["indices"], normalize=False).astype(np.int64).ravel()
        else:
            idx = np.arange(n_v, dtype=np.int64)
        if len(idx) % 3 != 0:
            scene.warn(f"primitive {name}: index count {len(idx)} is not a multiple of 3; the remainder is dropped")
            idx = idx[: len(idx) - len(idx) % 3]
        tri = idx.reshape(-1, 3)
        if len(tri) == 0:
            scene.warn(f"primitive {name}: no triangles; skipped")
            return
        if tri.max() >= n_v:
            scene.warn(f"primitive {name}: index out of range; skipped")
            return
        normals = reader.accessor(attrs["NORMAL"]) if "NORMAL" in attrs else None
        uvs = reader.accessor(attrs["TEXCOORD_0"]) if "TEXCOORD_0" in attrs else np.zeros((n_v, 2))
        for a in attrs:
            if a.startswith("COLOR_"):
                scene.warn(f"primitive {name}: vertex colours {a} ignored (the tracer ignores them)")
            elif a.startswith("JOINTS_") or a.startswith("WEIGHTS_"):
                scene.warn(f"primitive {name}: {a} ignored (no skinning)")
            elif a == "TANGENT":
                pass  # read below, for normal maps
            elif a.startswith("TEXCOORD_") and a != "TEXCOORD_0":
                pass  # only UvChannel::Uv1 textures would read it (warned per texture)
            elif a not in ("POSITION", "NORMAL", "TEXCOORD_0"):
                scene.warn(f"primitive {name}: attribute {a} ignored")
        if "targets" in prim:
            scene.warn(f"primitive {name}: morph targets ignored")
        p = Primitive()
        p.name = name
        # Bevy's loader gives each mesh entity an Aabb from the POSITION accessor's min/max;
        # `world_bounds` in src/scene_file.rs transforms its 8 corners.
        acc = doc["accessors"][attrs["POSITION"]]
        lo_o = np.array(acc["min"], dtype=np.float64) if "min" in acc else pos.min(axis=0)
        hi_o = np.array(acc["max"], dtype=np.float64) if "max" in acc else pos.max(axis=0)
        corners = np.array([[(hi_o if i & (1 << k) else lo_o)[k] for k in range(3)] for i in range(8)])
        p.aabb_corners = corners @ world[:3, :3].T + world[:3, 3]
        lin = world[:3, :3]
        p.positions = pos @ lin.T + world[:3, 3]
        if normals is not None:
            nm = np.linalg.inv(lin).T
            n = normals @ nm.T
            ln = np.linalg.norm(n, axis=1, keepdims=True)
            p.normals = np.where(ln > 0, n / np.where(ln > 0, ln, 1.0), 0.0)
        p.uvs = uvs
        material = doc.get("materials", [])[prim["material"]] if "material" in prim else {}
        if "normalTexture" in material:
            if "TANGENT" in attrs:
                t_obj = reader.accessor(attrs["TANGENT"])
            else:
                t_obj = uv_tangents(pos, normals, uvs, tri)
                scene.warn(f"primitive {name}: no TANGENT; tangents from UV derivatives averaged per vertex "
                           "(Lengyel), where Bevy generates MikkTSpace tangents: normal-mapped shading "
                           "differs slightly")
            p.tangents = tangents_to_world(t_obj, lin)
        # Mitsuba's face normal is cross(p1 - p0, p2 - p0) of the world positions. A mirroring
        # node reverses it; swapping two indices restores the object-space front, which is the
        # side the tracer (transform_normal of the object-space cross product) calls front.
        p.indices = tri[:, [0, 2, 1]] if inverted else tri
        p.material = material_index(prim.get("material"), inverted)
        scene.primitives.append(p)

    roots = []
    if "scenes" in doc and doc["scenes"]:
        si = doc.get("scene", 0)
        roots = doc["scenes"][si].get("nodes", [])
        if len(doc["scenes"]) > 1:
            scene.notes.append(f"the file has {len(doc['scenes'])} scenes; rendering scene {si}")
    else:
        children = {c for n in doc.get("nodes", []) for c in n.get("children", [])}
        roots = [i for i in range(len(doc.get("nodes", []))) if i not in children]
    for r in roots:
        visit(r, np.eye(4), frozenset())

    if "animations" in doc and doc["animations"]:
        scene.warn("animations ignored; the scene is rendered in its rest pose")

    if scene.primitives:
        allp = np.concatenate([p.positions for p in scene.primitives])
        scene.bounds = (allp.min(axis=0), allp.max(axis=0))
    for m in scene.materials:
        if m.unlit:
            m.exposure = exposure
    return scene


def tangents_to_world(t_obj, lin):
    """Object-space glTF tangents (xyz, sign w) to world space, as the tracer does: each vertex's
    xyz as a unit vector (scene::mesh stores it as an angle about the normal), then the linear
    part of the node's transform (bvh.wgsl transform_vector); w keeps its sign. Zero tangents
    stay zero (no usable tangent: no normal mapping there)."""
    t = np.asarray(t_obj, dtype=np.float64)
    xyz = t[:, :3]
    ln = np.linalg.norm(xyz, axis=1, keepdims=True)
    xyz = np.where(ln > 1e-12, xyz / np.where(ln > 1e-12, ln, 1.0), 0.0)
    w = np.where(t[:, 3:4] < 0.0, -1.0, 1.0) if t.shape[1] > 3 else np.ones((len(t), 1))
    return np.concatenate([xyz @ lin.T, w], axis=1)


def uv_tangents(pos, normals, uvs, tri):
    """Per-vertex tangents from the UV derivatives of the faces around each vertex (Lengyel,
    "Computing Tangent Space Basis Vectors for an Arbitrary Mesh", 2001), orthogonalised
    against the vertex normal, with the bitangent sign from the UV winding. An approximation of
    MikkTSpace, which Bevy uses: both agree on smooth, consistently mapped meshes."""
    pos = np.asarray(pos, dtype=np.float64)
    uvs = np.asarray(uvs, dtype=np.float64)
    p0, p1, p2 = pos[tri[:, 0]], pos[tri[:, 1]], pos[tri[:, 2]]
    w0, w1, w2 = uvs[tri[:, 0]], uvs[tri[:, 1]], uvs[tri[:, 2]]
    e1, e2 = p1 - p0, p2 - p0
    d1, d2 = w1 - w0, w2 - w0
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    ok = np.abs(det) > 1e-20
    r = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)[:, None]
    sdir = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * r
    tdir = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * r
    tan = np.zeros_like(pos)
    bit = np.zeros_like(pos)
    for k in range(3):
        np.add.at(tan, tri[:, k], sdir)
        np.add.at(bit, tri[:, k], tdir)
    if normals is None:
        n = np.zeros_like(pos)
        fn = np.cross(e1, e2)
        for k in range(3):
            np.add.at(n, tri[:, k], fn)
    else:
        n = np.asarray(normals, dtype=np.float64)
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(ln > 0, n / np.where(ln > 0, ln, 1.0), 0.0)
    t = tan - n * np.sum(n * tan, axis=1, keepdims=True)
    lt = np.linalg.norm(t, axis=1, keepdims=True)
    t = np.where(lt > 1e-12, t / np.where(lt > 1e-12, lt, 1.0), 0.0)
    w = np.where(np.sum(np.cross(n, t) * bit, axis=1, keepdims=True) < 0.0, -1.0, 1.0)
    return np.concatenate([t, w], axis=1)


def viewer_camera(scene, yfov=math.pi / 4.0):
    """`framing_transform(world_bounds(..), fov)` of src/scene_file.rs (the glTF viewer's framing
    of a file without a camera, Bevy's default fov pi/4): from the box centre c, towards
    normalize(0, 0.35, 1) at distance radius / sin(fov / 2) with radius = |max - min| / 2 over
    the mesh Aabb corners, looking at c with +Y up; near = max(|max - min| * 1e-4, 1e-4)."""
    corners = np.concatenate([p.aabb_corners for p in scene.primitives])
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    c = 0.5 * (lo + hi)
    radius = max(float(np.linalg.norm(hi - lo)) * 0.5, 1e-3)
    dist = radius / max(math.sin(yfov * 0.5), 1e-3)
    direction = np.array([0.0, 0.35, 1.0])
    direction /= np.linalg.norm(direction)
    eye = c + direction * dist
    # Transform::looking_at(c, Y): back = -forward, right = Y x back, up = back x right.
    back = eye - c
    back /= np.linalg.norm(back)
    right = np.cross([0.0, 1.0, 0.0], back)
    right /= np.linalg.norm(right)
    up = np.cross(back, right)
    cam = Camera()
    cam.name = "fallback (viewer framing)"
    cam.fallback = True
    cam.yfov = yfov
    cam.world = np.eye(4)
    cam.world[:3, 0], cam.world[:3, 1], cam.world[:3, 2] = right, up, back
    cam.world[:3, 3] = eye
    cam.znear = max(float(np.linalg.norm(hi - lo)) * 1e-4, 1e-4)
    return cam


def fallback_camera(scene, aspect, yfov=math.radians(45.0)):
    """No camera in the file: look down -Z (up +Y) at the bounding box from +Z, so that the box's
    front face (its x/y extent at z = max z) exactly fills the view in both directions:

        c = box centre; hx, hy = half extents in x and y; t = tan(yfov / 2)
        d = max(hy / t, hx / (t * aspect)); eye = (c.x, c.y, max.z + d); yfov = 45 degrees
    """
    lo, hi = scene.bounds
    c = 0.5 * (lo + hi)
    hx, hy = 0.5 * (hi[0] - lo[0]), 0.5 * (hi[1] - lo[1])
    t = math.tan(yfov / 2.0)
    d = max(hy / t, hx / (t * aspect))
    if d <= 0:
        d = 1.0
    cam = Camera()
    cam.name = "fallback"
    cam.fallback = True
    cam.yfov = yfov
    cam.world = np.eye(4)
    cam.world[:3, 3] = [c[0], c[1], hi[2] + d]
    cam.znear = 0.01 * d
    return cam
