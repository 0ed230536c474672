"""Mesh files (OBJ, PLY, GLB/glTF) -> plain mesh parts with PBR materials, via trimesh."""
import json
import logging
import struct
from dataclasses import dataclass, field
from fnmatch import fnmatch
from pathlib import Path

import numpy as np
import trimesh

from scenes import exact_math
from scenes.conventions import Y_UP_TO_Z_UP
from scenes.errors import InputError

log = logging.getLogger(__name__)


@dataclass
class Material:
    """PBR parameters: base_color linear RGB; texture uint8 (H, W, 3|4) sRGB-encoded. `given`:
    a file or the manifest gave its colour, texture or name; else the class's default colour is
    rendered (scenes/default_materials.py)."""
    base_color: tuple = (0.6, 0.6, 0.6)
    texture: np.ndarray | None = None
    roughness: float = 0.6
    metallic: float = 0.0
    name: str = ""
    given: bool = False


@dataclass
class MeshPart:
    """One renderable piece in its object space: vertices (V, 3) float64 metres, faces (F, 3)."""
    name: str
    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None = None           # (V, 2), v up (OBJ convention)
    material: Material = field(default_factory=Material)
    node_transform: np.ndarray = field(default_factory=lambda: np.eye(4))  # object <- part


def srgb_to_linear(c):
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def material_from_visual(visual) -> tuple[Material, np.ndarray | None]:
    """trimesh visual -> (Material, per-vertex uv or None)."""
    mat = Material()
    uv = None
    if isinstance(visual, trimesh.visual.texture.TextureVisuals):
        src = visual.material
        if getattr(visual, "uv", None) is not None and len(visual.uv):
            uv = np.asarray(visual.uv, np.float64)
        if isinstance(src, trimesh.visual.material.PBRMaterial):
            if src.baseColorFactor is not None:
                mat.base_color = tuple(np.asarray(src.baseColorFactor[:3], np.float64) / 255.0)
            if src.baseColorTexture is not None:
                mat.texture = np.asarray(src.baseColorTexture.convert("RGB"))
            if src.roughnessFactor is not None:
                mat.roughness = float(src.roughnessFactor)
            if src.metallicFactor is not None:
                mat.metallic = float(src.metallicFactor)
            mat.name = src.name or ""
            mat.given = src.baseColorFactor is not None or src.baseColorTexture is not None or bool(mat.name)
        elif isinstance(src, trimesh.visual.material.SimpleMaterial):
            if src.diffuse is not None:
                mat.base_color = tuple(srgb_to_linear(np.asarray(src.diffuse[:3]) / 255.0))
            if src.image is not None:
                mat.texture = np.asarray(src.image.convert("RGB"))
                mat.base_color = (1.0, 1.0, 1.0)
            mat.name = src.name or ""
            mat.given = src.diffuse is not None or src.image is not None or bool(mat.name)
    elif isinstance(visual, trimesh.visual.color.ColorVisuals) and visual.defined:
        mat.base_color = tuple(srgb_to_linear(np.asarray(visual.main_color[:3]) / 255.0))
        mat.given = True
    if mat.texture is None:
        uv = None
    return mat, uv


# glTF extensions whose meaning we keep; a file that *requires* any other one is refused, since
# ignoring it (what trimesh does) silently gives wrong geometry or materials.
SUPPORTED_REQUIRED_GLTF_EXTENSIONS = {"KHR_draco_mesh_compression"}


def gltf_json(path):
    """The JSON part of a .glb or .gltf file (None if it cannot be read as one). Reads only the
    header and the JSON chunk: trimesh reads the (possibly large) binary chunk itself."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(20)
            if head[:4] != b"glTF":
                return json.loads(head + fh.read())
            length, kind = struct.unpack("<II", head[12:20])
            return json.loads(fh.read(length)) if kind == 0x4E4F534A else None  # 'JSON'
    except (ValueError, struct.error, UnicodeDecodeError, OSError):
        return None


def _check_gltf(path, exclude=()):
    """Refuse required extensions we cannot honour; warn about skinned nodes (bind pose)."""
    doc = gltf_json(path)
    if not isinstance(doc, dict):
        return
    for ext in doc.get("extensionsRequired", []) or []:
        if ext not in SUPPORTED_REQUIRED_GLTF_EXTENSIONS:
            raise InputError(f"glTF requires extension '{ext}', which hsi-render does not support; "
                             f"export the file without it", file=path, field="extensionsRequired")
        if ext == "KHR_draco_mesh_compression":
            try:
                import DracoPy  # noqa: F401  (trimesh decodes Draco only when it is installed)
            except ImportError:
                raise InputError("glTF is Draco-compressed and DracoPy is not installed: "
                                 "`pip install DracoPy`", file=path, field="extensionsRequired") from None
    skinned = [n.get("name", f"#{i}") for i, n in enumerate(doc.get("nodes", []))
               if "skin" in n and not any(fnmatch(n.get("name", ""), pattern) for pattern in exclude)]
    if skinned:
        log.warning("%s: skinned node(s) %s are loaded in their bind pose (glTF skins are not posed); "
                    "leave them out with `exclude: [%s]`", path, ", ".join(skinned), ", ".join(map(repr, skinned)))


def part_from_trimesh(name, mesh, path, node_transform=None):
    if not isinstance(mesh, trimesh.Trimesh):
        return None  # point clouds, paths: nothing to render
    if len(mesh.faces) == 0:
        raise InputError(f"mesh '{name}' has zero faces", file=path, field=f"node '{name}'")
    if not np.isfinite(mesh.vertices).all():
        raise InputError(f"mesh '{name}' has NaN/inf vertices", file=path, field=f"node '{name}'")
    if not (np.ptp(mesh.vertices, axis=0) > 0).any() or not mesh.area > 0:
        # e.g. Draco-compressed glTF read without a decoder: every vertex at the origin
        raise InputError(f"mesh '{name}' is degenerate (all {len(mesh.faces)} faces have zero area)",
                         file=path, field=f"node '{name}'")
    material, uv = material_from_visual(mesh.visual)
    return MeshPart(name, np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64),
                    uv, material, np.eye(4) if node_transform is None else np.asarray(node_transform))


def _node_transform(graph, node):
    """base-from-node along the scene graph's edges, composed in a fixed order (trimesh's own
    `graph[node]` multiplies through BLAS, whose bits depend on the CPU kernel)."""
    edges = graph.transforms.edge_data
    path = graph.transforms.shortest_path(graph.base_frame, node)
    matrix = np.eye(4)
    for parent, child in zip(path[:-1], path[1:]):
        if (parent, child) in edges:
            step = edges[(parent, child)].get("matrix", np.eye(4))
        else:  # an edge stored the other way round
            step = exact_math.inverse_affine(edges[(child, parent)].get("matrix", np.eye(4)))
        matrix = exact_math.matmul(matrix, np.asarray(step, np.float64))
    return matrix


def _check_exclude(nodes, exclude, path):
    """A pattern that matches no node is most likely a typo (a warning naming it); one list that
    leaves no node is an error saying so, not that the file is empty."""
    for pattern in exclude:
        if not any(fnmatch(node, pattern) for node in nodes):
            log.warning("%s: exclude pattern '%s' matches none of its %d node(s) (e.g. %s)", path, pattern,
                        len(nodes), ", ".join(sorted(nodes)[:3]))
    if exclude and nodes and all(any(fnmatch(node, p) for p in exclude) for node in nodes):
        raise InputError(f"exclude {list(exclude)} leaves none of its {len(nodes)} node(s)", file=path,
                         field="exclude")


def load_mesh_parts(path, up="z", exclude=()) -> list[MeshPart]:
    """All mesh parts of a file, each with its node transform (scene-graph placement), z-up.
    exclude: fnmatch patterns on node names to leave out."""
    path = Path(path)
    if path.is_dir():
        raise InputError("is a folder, not a mesh file", file=path)
    if not path.is_file():
        raise InputError("mesh file not found", file=path)
    is_gltf = path.suffix.lower() in (".glb", ".gltf")
    if is_gltf:
        _check_gltf(path, exclude)
    try:
        # PartNet-Mobility's materials point at ../images/: let texture paths leave the folder.
        resolver = trimesh.resolvers.FilePathResolver(path.parent, allow_anywhere=True)
        scene = trimesh.load(path, force="scene", process=False, resolver=resolver)
    except Exception as exc:  # trimesh raises many kinds for corrupt files
        raise InputError(f"cannot read mesh ({type(exc).__name__}: {exc})", file=path) from None
    parts = []
    # glTF is y-up by definition; other files say so in the manifest (`up: y`).
    axis_fix = Y_UP_TO_Z_UP if (up == "y" or path.suffix.lower() in (".glb", ".gltf")) else np.eye(4)
    nodes = list(scene.graph.nodes_geometry)
    _check_exclude(nodes, exclude, path)
    for node_name in nodes:
        if any(fnmatch(node_name, pattern) for pattern in exclude):
            continue
        geometry_name = scene.graph.transforms.node_data[node_name]["geometry"]
        part = part_from_trimesh(node_name, scene.geometry[geometry_name], path,
                                  exact_math.matmul(axis_fix, _node_transform(scene.graph, node_name)))
        if part is not None:
            parts.append(part)
    if not parts:
        raise InputError("mesh file holds no triangles", file=path)
    return parts


def group_parts(parts, expand, node_classes, default_class, base_name):
    """Group parts into instances: {instance_name: (class, [parts])}."""
    if not expand:
        return {base_name: (default_class, parts)}
    groups = {}
    for part in parts:
        cls = next((c for pattern, c in node_classes.items() if fnmatch(part.name, pattern)), default_class)
        groups[f"{base_name}/{part.name}"] = (cls, [part])
    return groups


def ensure_uv(part: MeshPart) -> MeshPart:
    """Give a textured part UVs with xatlas when its file had none (vertices are split at seams)."""
    if part.uv is not None or part.material.texture is None:
        return part
    import xatlas

    vmapping, faces, uv = xatlas.parametrize(part.vertices.astype(np.float32), part.faces.astype(np.uint32))
    part.vertices = part.vertices[vmapping]
    part.faces = faces.astype(np.int64)
    part.uv = uv.astype(np.float64)
    return part
