"""A glTF 2.0 / GLB character's skin as plain arrays: its joints (names, parents, bind matrices)
and every mesh it skins (bind-pose vertices, faces, up to 8 influences per vertex, UVs, PBR
material), Draco-compressed or not. pygltflib parses the document; accessors are decoded here
with numpy, Draco primitives with DracoPy (joints and weights by the extension's unique ids)."""
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenes import exact_math
from scenes.errors import InputError

_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
_NORMALISED_MAX = {np.uint8: 255.0, np.uint16: 65535.0}
MAX_ACCESSOR_ROWS = 2 ** 24  # rows an accessor without data (zeros) may declare: far past any character
# Bounds on a character file's lists, checked on its JSON before the glTF parser builds anything
# (10^6 nodes kept pygltflib busy for minutes): far past any rig (CC4: ~300 nodes, ~200 joints).
MAX_NODES, MAX_JOINTS, MAX_ACCESSORS, MAX_MESHES = 100_000, 4_096, 100_000, 10_000
MAX_COORDINATE = 1e6      # |position| in the bind space (units may be centimetres: still far past a body)
MAX_UV = 1e4              # |texture coordinate|: repeats past this are a forged file, not a layout
MAX_BUFFER_BYTES = 2 ** 31
# extensions a file may require that this reader honours (glTF: refuse any other it requires)
SUPPORTED_REQUIRED = {"KHR_draco_mesh_compression", "KHR_materials_emissive_strength", "KHR_texture_transform",
                      "KHR_mesh_quantization"}
_INDEX_COMPONENTS = (5121, 5123, 5125)  # glTF: indices are unsigned integers


@dataclass
class CharacterMaterial:
    """PBR parameters of a skinned primitive: base colour factor (linear RGBA), its texture as
    encoded image bytes (PNG/JPEG; sRGB), alpha mode and cutoff, roughness, metallic, and the
    normal (tangent space) and metallic-roughness (G roughness, B metallic) textures' bytes."""
    name: str = ""
    base_color: tuple = (1.0, 1.0, 1.0, 1.0)
    texture: bytes | None = None
    normal_texture: bytes | None = None
    metallic_roughness_texture: bytes | None = None
    alpha_mode: str = "OPAQUE"
    alpha_cutoff: float = 0.5
    roughness: float = 1.0
    metallic: float = 1.0
    source: Path | None = None  # the character file, for messages about its textures


@dataclass
class SkinnedMesh:
    """One skinned primitive in the skin's bind space: vertices (V, 3), faces (F, 3), joints
    (V, K) indices into the skin's joints, weights (V, K) summing to 1, uv (V, 2) or None."""
    name: str
    vertices: np.ndarray
    faces: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    uv: np.ndarray | None = None
    material: CharacterMaterial = field(default_factory=CharacterMaterial)
    colors: np.ndarray | None = None  # (V, 3) linear vertex colours (COLOR_0), multiplying the base colour


@dataclass
class CharacterSkin:
    """The skin: joint names, parents (index into the joints, -1 for a root), inverse bind
    matrices (J, 4, 4) and the meshes it deforms; `file` for messages; `vrm_bones`: the VRM
    humanoid extension's {bone: joint index} where the file has one."""
    file: Path
    joint_names: list
    parents: np.ndarray
    inverse_bind: np.ndarray
    meshes: list
    vrm_bones: dict | None = None

    @property
    def bind(self):
        """(J, 4, 4) joint matrices of the bind pose (the inverse bind matrices inverted, by
        exact_math: LAPACK's inverse depends on the CPU kernel)."""
        return exact_math.inverse_affine(self.inverse_bind)


def _accessor(doc, blob, index, file, what):
    """An accessor's rows, each declared size checked against the bytes its buffer view holds
    before anything is allocated (a file from elsewhere may declare any count)."""
    if not isinstance(index, int) or not 0 <= index < len(doc.accessors):
        raise InputError(f"names accessor {index!r}, which the file does not have", file=file, field=what)
    acc = doc.accessors[index]
    if acc.componentType not in _COMPONENT or acc.type not in _WIDTH or not isinstance(acc.count, int) or acc.count < 0:
        raise InputError(f"accessor {index} has componentType {acc.componentType!r}, type {acc.type!r}, count "
                         f"{acc.count!r}", file=file, field=what)
    if acc.bufferView is None:
        if acc.count > MAX_ACCESSOR_ROWS:
            raise InputError(f"accessor {index} declares {acc.count} rows of zeros", file=file, field=what)
        return np.zeros((acc.count, _WIDTH[acc.type]), _COMPONENT[acc.componentType])
    if not 0 <= acc.bufferView < len(doc.bufferViews):
        raise InputError(f"accessor {index} names buffer view {acc.bufferView}, which the file does not have",
                         file=file, field=what)
    view = doc.bufferViews[acc.bufferView]
    dtype = np.dtype(_COMPONENT[acc.componentType])
    width = _WIDTH[acc.type]
    element = dtype.itemsize * width
    # Every number the file declares is checked before a view of the bytes is made: a negative or
    # misaligned stride once walked before the buffer (a SIGSEGV, or process memory in the output).
    numbers = {"byteStride": view.byteStride, "bufferView.byteOffset": view.byteOffset,
               "bufferView.byteLength": view.byteLength, "accessor.byteOffset": acc.byteOffset}
    for name, number in numbers.items():
        if number is not None and (not isinstance(number, int) or isinstance(number, bool) or number < 0):
            raise InputError(f"accessor {index} ({what}): {name} {number!r} is not a byte count", file=file,
                             field=what)
    stride = view.byteStride or element
    if stride < element or stride % dtype.itemsize or (view.byteStride is not None and not 4 <= stride <= 252):
        raise InputError(f"accessor {index} ({what}): byteStride {stride} does not fit its {element}-byte elements "
                         f"(glTF: 4..252, a multiple of the component size)", file=file, field=what)
    view_start, view_length = view.byteOffset or 0, view.byteLength or 0
    start = view_start + (acc.byteOffset or 0)
    end = start + stride * (acc.count - 1) + element if acc.count else start
    if view_start + view_length > len(blob) or end > view_start + view_length or start > len(blob):
        raise InputError(f"accessor {index} ({what}) reaches past its buffer", file=file, field=what)
    raw = np.frombuffer(blob, np.uint8, end - start, start)
    rows = np.lib.stride_tricks.as_strided(raw, (acc.count, dtype.itemsize * width), (stride, 1))
    out = np.ascontiguousarray(rows).view(dtype).reshape(acc.count, width)
    if acc.normalized and dtype.type in _NORMALISED_MAX:
        out = out.astype(np.float32) / _NORMALISED_MAX[dtype.type]
    return out


def _draco(doc, blob, primitive, file):
    """{attribute name: array} and faces of a KHR_draco_mesh_compression primitive."""
    import DracoPy

    ext = primitive.extensions["KHR_draco_mesh_compression"]
    view = doc.bufferViews[ext["bufferView"]]
    data = blob[(view.byteOffset or 0):(view.byteOffset or 0) + view.byteLength]
    try:
        mesh = DracoPy.decode(data)
    except Exception as exc:  # noqa: BLE001  (DracoPy raises its own kinds for corrupt data)
        raise InputError(f"cannot decode a Draco primitive ({exc})", file=file) from None
    out = {}
    for name, unique_id in ext["attributes"].items():
        if name == "POSITION":
            out[name] = np.asarray(mesh.points, np.float32).reshape(-1, 3)
        else:
            attribute = mesh.get_attribute_by_unique_id(unique_id)
            out[name] = np.asarray(attribute["data"]).reshape(len(mesh.points), -1)
    return out, np.asarray(mesh.faces, np.int64).reshape(-1, 3)


def _material(doc, blob, index, file=None):
    if index is None:
        return CharacterMaterial()
    m = doc.materials[index]
    pbr = m.pbrMetallicRoughness

    def image_bytes(info):
        """The encoded image a textureInfo names, when the file holds it (GLB buffer views)."""
        if info is None:
            return None
        image = doc.images[doc.textures[info.index].source]
        if image.bufferView is None:
            return None
        view = doc.bufferViews[image.bufferView]
        return bytes(blob[(view.byteOffset or 0):(view.byteOffset or 0) + view.byteLength])
    base_color = tuple(pbr.baseColorFactor) if pbr and pbr.baseColorFactor else (1, 1, 1, 1)
    if len(base_color) != 4 or not all(isinstance(c, (int, float)) and 0 <= c <= 1 for c in base_color):
        raise InputError(f"material {m.name or index}: baseColorFactor {list(base_color)} is not four numbers in "
                         f"[0, 1]", file=file, field="materials.baseColorFactor")
    return CharacterMaterial(
        name=m.name or "", base_color=base_color, source=file,
        texture=image_bytes(pbr.baseColorTexture if pbr else None), normal_texture=image_bytes(m.normalTexture),
        metallic_roughness_texture=image_bytes(pbr.metallicRoughnessTexture if pbr else None),
        alpha_mode=m.alphaMode or "OPAQUE",
        alpha_cutoff=0.5 if m.alphaCutoff is None else float(m.alphaCutoff),
        roughness=1.0 if pbr is None or pbr.roughnessFactor is None else float(pbr.roughnessFactor),
        metallic=1.0 if pbr is None or pbr.metallicFactor is None else float(pbr.metallicFactor))


def _parents(doc, joints, path):
    """Each joint's parent joint (-1 for a root): a forest, else one line (the walks up the
    skeleton would never end on a cycle)."""
    position = {node: i for i, node in enumerate(joints)}
    parents = np.full(len(joints), -1, np.int64)
    for node_index, node in enumerate(doc.nodes):
        for child in node.children or []:
            if child in position and node_index in position:
                if parents[position[child]] >= 0:
                    raise InputError(f"node {child} has two parents", file=path, field="nodes.children")
                parents[position[child]] = position[node_index]
    # a cycle, found in one pass (each joint visited once: the walk per joint was quadratic, minutes
    # for 3x10^4 chained joints)
    state = np.zeros(len(joints), np.int8)  # 0 unseen, 1 on the current walk, 2 reaches a root
    for k in range(len(joints)):
        walk, a = [], k
        while a >= 0 and state[a] == 0:
            state[a] = 1
            walk.append(a)
            a = parents[a]
        if a >= 0 and state[a] == 1:
            raise InputError(f"the skeleton has a cycle through node {joints[a]}", file=path, field="nodes.children")
        state[walk] = 2
    return parents


def _vrm_bones(doc, joints):
    """VRM 0.x (`VRM.humanoid.humanBones` list) or 1.0 (`VRMC_vrm.humanoid.humanBones` map)."""
    position = {node: i for i, node in enumerate(joints)}
    ext = doc.extensions or {}
    if "VRMC_vrm" in ext:
        bones = ext["VRMC_vrm"].get("humanoid", {}).get("humanBones", {})
        pairs = [(name, entry.get("node")) for name, entry in bones.items()]
    elif "VRM" in ext:
        pairs = [(entry.get("bone"), entry.get("node")) for entry in ext["VRM"].get("humanoid", {}).get("humanBones", [])]
    else:
        return None
    return {name: position[node] for name, node in pairs if node in position}


def load_skin(path, skin=None):
    """The character's skin (CharacterSkin). `skin`: which one, by index or by the name of a
    node it skins, when the file has several; one line naming the file otherwise."""
    import pygltflib

    path = Path(path)
    if not path.is_file():
        raise InputError("character file not found", file=path, field="character")
    _check_json_bounds(path)
    try:
        doc = pygltflib.GLTF2().load(str(path))
        blob = doc.binary_blob() or b""
    except Exception as exc:  # noqa: BLE001  (pygltflib raises many kinds for damaged files)
        raise InputError(f"not a readable glTF/GLB ({type(exc).__name__}: {exc})", file=path) from None
    if doc is not None and not blob:
        blob = _external_buffer(doc, path)
    unknown = sorted(set(doc.extensionsRequired or []) - SUPPORTED_REQUIRED) if doc is not None else []
    if unknown:
        raise InputError(f"requires the glTF extension(s) {', '.join(map(str, unknown))}, which hsi-render cannot "
                         f"honour", file=path, field="extensionsRequired")
    if doc is None or not doc.skins:
        raise InputError("has no skin: a character must be a rigged (skinned) glTF", file=path, field="skins")
    try:
        return _read_skin(doc, blob, path, skin)
    except (KeyError, IndexError, TypeError, AttributeError, ValueError) as exc:
        if isinstance(exc, InputError):
            raise
        # a structure pygltflib parsed but that does not hold together (an index past a list, a missing field)
        raise InputError(f"malformed glTF ({type(exc).__name__}: {exc})", file=path) from None


def _check_json_bounds(path):
    """The file's JSON (a .gltf, or a GLB's JSON chunk) counted before pygltflib parses it: a
    second read of the JSON alone, as json.loads is fast where pygltflib's objects took minutes."""
    import json
    import struct

    with open(path, "rb") as f:
        head = f.read(20)
        if head[:4] == b"glTF":
            if len(head) < 20:
                raise InputError("a truncated GLB header", file=path)
            length = struct.unpack("<I", head[12:16])[0]
            if length > path.stat().st_size:
                raise InputError(f"its JSON chunk declares {length} bytes, past the file's end", file=path)
            text = f.read(length)
        else:
            text = head + f.read()
    try:
        data = json.loads(text)
    except (ValueError, RecursionError, UnicodeDecodeError) as exc:
        raise InputError(f"not a readable glTF/GLB (its JSON: {type(exc).__name__})", file=path) from None
    if not isinstance(data, dict):
        raise InputError("its JSON is not a glTF document", file=path)
    for key, bound in (("nodes", MAX_NODES), ("accessors", MAX_ACCESSORS), ("meshes", MAX_MESHES)):
        if isinstance(data.get(key), list) and len(data[key]) > bound:
            raise InputError(f"{len(data[key])} {key} (more than {bound}: not a character)", file=path, field=key)
    for k, skin in enumerate(data.get("skins") or []):
        joints = skin.get("joints") if isinstance(skin, dict) else None
        if isinstance(joints, list) and len(joints) > MAX_JOINTS:
            raise InputError(f"skin {k} has {len(joints)} joints (more than {MAX_JOINTS})", file=path,
                             field="skins.joints")


def _external_buffer(doc, path):
    """A .gltf's one buffer: a data: URI (base64) or a sidecar file inside the .gltf's folder
    (exporters write both); b"" when it has none."""
    import base64
    import binascii

    if not doc.buffers:
        return b""
    if len(doc.buffers) > 1:
        raise InputError(f"{len(doc.buffers)} buffers: one buffer (a GLB, or a .gltf with one) is read",
                         file=path, field="buffers")
    uri = doc.buffers[0].uri
    if not isinstance(uri, str) or not uri:
        return b""
    if uri.startswith("data:"):
        header, _, payload = uri.partition(",")
        if not header.endswith(";base64") or len(payload) > MAX_BUFFER_BYTES * 4 // 3:
            raise InputError("its buffer's data: URI is not base64 data within the size bound", file=path,
                             field="buffers.uri")
        try:
            return base64.b64decode(payload, validate=True)
        except (binascii.Error, ValueError):
            raise InputError("its buffer's data: URI is not valid base64", file=path, field="buffers.uri") from None
    from urllib.parse import unquote

    sidecar = path.parent / unquote(uri)
    folder = path.parent.resolve()
    if Path(unquote(uri)).is_absolute() or sidecar.is_symlink() or folder not in sidecar.resolve().parents:
        raise InputError(f"its buffer {uri!r} is not a file inside the .gltf's folder", file=path, field="buffers.uri")
    if not sidecar.is_file():
        raise InputError(f"its buffer file {uri!r} is missing", file=path, field="buffers.uri")
    if sidecar.stat().st_size > MAX_BUFFER_BYTES:
        raise InputError(f"its buffer file {uri!r} is over {MAX_BUFFER_BYTES} bytes", file=path, field="buffers.uri")
    return sidecar.read_bytes()


def _read_skin(doc, blob, path, skin):
    skinned_nodes = [(i, n) for i, n in enumerate(doc.nodes) if n.skin is not None and n.mesh is not None]
    if skin is None:
        if len(doc.skins) > 1:
            names = ", ".join(sorted({n.name or f"#{i}" for i, n in skinned_nodes}))
            raise InputError(f"has {len(doc.skins)} skins; choose one with `human.character.skin:` (an index or one of "
                             f"the nodes they skin: {names})", file=path, field="skins")
        chosen = 0
    elif isinstance(skin, int):
        chosen = skin
    else:
        chosen = next((n.skin for _, n in skinned_nodes if n.name == skin), None)
        if chosen is None:
            raise InputError(f"no node named {skin!r} is skinned", file=path, field="human.character.skin")
    if not 0 <= chosen < len(doc.skins):
        raise InputError(f"has no skin {chosen}", file=path, field="human.character.skin")
    gltf_skin = doc.skins[chosen]
    joints = list(gltf_skin.joints or [])
    if not joints or any(not isinstance(j, int) or not 0 <= j < len(doc.nodes) for j in joints) or \
            len(set(joints)) != len(joints):
        raise InputError("the skin's joints must be distinct nodes of the file", file=path, field="skins.joints")
    if gltf_skin.inverseBindMatrices is None:
        inverse_bind = np.tile(np.eye(4), (len(joints), 1, 1))
    else:  # column-major 4x4s
        inverse_bind = _accessor(doc, blob, gltf_skin.inverseBindMatrices, path, "inverseBindMatrices")
        inverse_bind = inverse_bind.reshape(-1, 4, 4).transpose(0, 2, 1).astype(np.float64)
    if len(inverse_bind) != len(joints) or not np.isfinite(inverse_bind).all() or \
            np.abs(inverse_bind).max(initial=0) > MAX_COORDINATE or \
            np.any(np.abs(exact_math.determinant_3x3(inverse_bind[:, :3, :3])) < 1e-12):
        raise InputError("inverseBindMatrices are not one invertible matrix per joint", file=path,
                         field="inverseBindMatrices")
    for node_index, node in skinned_nodes:  # a mesh node naming a skin the file lacks was dropped unsaid
        if not isinstance(node.skin, int) or not 0 <= node.skin < len(doc.skins):
            raise InputError(f"node {node.name or node_index} names skin {node.skin!r}, which the file does not have",
                             file=path, field="nodes.skin")
    meshes = []
    for node_index, node in skinned_nodes:
        if node.skin != chosen:
            continue
        for k, primitive in enumerate(doc.meshes[node.mesh].primitives):
            meshes.append(_skinned_primitive(doc, blob, primitive, f"{node.name or node_index}.{k}", len(joints), path))
    if not meshes:
        raise InputError("its skin deforms no mesh", file=path, field="skins")
    return CharacterSkin(path, [doc.nodes[j].name or f"node{j}" for j in joints], _parents(doc, joints, path),
                         inverse_bind, meshes, _vrm_bones(doc, joints))


def _skinned_primitive(doc, blob, primitive, name, joint_count, path):
    attrs = primitive.attributes
    if primitive.extensions and "KHR_draco_mesh_compression" in primitive.extensions:
        arrays, faces = _draco(doc, blob, primitive, path)
    else:
        arrays = {key: _accessor(doc, blob, getattr(attrs, key), path, f"{name}.{key}")
                  for key in ("POSITION", "TEXCOORD_0", "COLOR_0", "JOINTS_0", "JOINTS_1", "WEIGHTS_0", "WEIGHTS_1")
                  if getattr(attrs, key, None) is not None}
        count = len(arrays["POSITION"])
        if primitive.indices is not None:
            if not isinstance(primitive.indices, int) or not 0 <= primitive.indices < len(doc.accessors) or \
                    doc.accessors[primitive.indices].componentType not in _INDEX_COMPONENTS:
                raise InputError(f"primitive {name}: indices must be an accessor of unsigned integers", file=path,
                                 field=f"{name}.indices")
            indices = _accessor(doc, blob, primitive.indices, path, f"{name}.indices")
            if indices.size % 3:
                raise InputError(f"primitive {name}: {indices.size} indices are not whole triangles", file=path,
                                 field=f"{name}.indices")
            faces = indices.reshape(-1, 3).astype(np.int64)
        else:
            if count % 3:
                raise InputError(f"primitive {name}: {count} vertices without indices are not whole triangles",
                                 file=path, field=f"{name}.POSITION")
            faces = np.arange(count).reshape(-1, 3)
        extra = getattr(attrs, "_extra", None) or {}
        for key in ("JOINTS_1", "WEIGHTS_1"):  # pygltflib keeps attributes it does not name as extras
            if key not in arrays and key in extra:
                arrays[key] = _accessor(doc, blob, extra[key], path, f"{name}.{key}")
    if primitive.mode not in (None, 4):
        raise InputError(f"primitive {name} is not a triangle list (mode {primitive.mode})", file=path)
    if "JOINTS_0" not in arrays or "WEIGHTS_0" not in arrays:
        raise InputError(f"skinned primitive {name} has no JOINTS_0/WEIGHTS_0: a skin with no weights", file=path,
                         field="WEIGHTS_0")
    vertices = np.asarray(arrays["POSITION"], np.float64)
    for key in ("TEXCOORD_0", "COLOR_0", "JOINTS_0", "JOINTS_1", "WEIGHTS_0", "WEIGHTS_1"):
        if key in arrays and len(arrays[key]) != len(vertices):  # short UVs were read as zeros
            raise InputError(f"primitive {name}: {key} has {len(arrays[key])} rows for {len(vertices)} vertices",
                             file=path, field=f"{name}.{key}")
    if not len(faces):
        raise InputError(f"primitive {name} has no triangles", file=path, field=f"{name}.indices")
    if np.isfinite(vertices).all() and np.abs(vertices).max(initial=0) > MAX_COORDINATE:
        raise InputError(f"primitive {name}: positions up to {np.abs(vertices).max():.3g} (bound "
                         f"{MAX_COORDINATE:g}): not a character's scale", file=path, field=f"{name}.POSITION")
    if "TEXCOORD_0" in arrays:
        uv_values = np.asarray(arrays["TEXCOORD_0"], np.float64)
        if not np.isfinite(uv_values).all() or np.abs(uv_values).max(initial=0) > MAX_UV:
            raise InputError(f"primitive {name}: texture coordinates NaN, inf or past {MAX_UV:g}", file=path,
                             field=f"{name}.TEXCOORD_0")
    joints = np.concatenate([arrays[k] for k in ("JOINTS_0", "JOINTS_1") if k in arrays], 1).astype(np.int64)
    weights = np.concatenate([arrays[k] for k in ("WEIGHTS_0", "WEIGHTS_1") if k in arrays], 1).astype(np.float64)
    if joints.shape != weights.shape or len(joints) != len(vertices):
        raise InputError(f"primitive {name}: joints {joints.shape} and weights {weights.shape} do not match its "
                         f"{len(vertices)} vertices", file=path, field="JOINTS_0")
    total = weights.sum(1)
    if not np.isfinite(weights).all() or (weights < 0).any() or np.any(total <= 1e-6):
        raise InputError(f"primitive {name}: {int(np.sum(total <= 1e-6))} vertices have no skin weight (or weights "
                         f"are negative or not finite)", file=path, field="WEIGHTS_0")
    if ((joints < 0) | (joints >= joint_count))[weights > 0].any():
        raise InputError(f"primitive {name}: a joint index outside the skin's {joint_count} joints", file=path,
                         field="JOINTS_0")
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise InputError(f"primitive {name}: a face index outside its {len(vertices)} vertices", file=path)
    if not np.isfinite(vertices).all():
        raise InputError(f"primitive {name}: NaN or inf positions", file=path, field="POSITION")
    uv = np.asarray(arrays["TEXCOORD_0"], np.float64) if "TEXCOORD_0" in arrays else None
    return SkinnedMesh(name, vertices, faces, np.where(weights > 0, joints, 0), weights / total[:, None], uv,
                       _material(doc, blob, primitive.material, path), _colors(arrays.get("COLOR_0"), len(vertices)))


def _colors(values, count):
    """COLOR_0 as (V, 3) linear RGB in [0, 1] (normalised integers scaled; glTF's are linear)."""
    if values is None or len(values) != count:
        return None
    values = np.asarray(values)
    if values.dtype.kind in "ui":  # Draco hands back the stored integers
        values = values / float(np.iinfo(values.dtype).max)
    colors = np.asarray(values, np.float64)[:, :3]
    return np.clip(colors, 0.0, 1.0) if np.isfinite(colors).all() else None
