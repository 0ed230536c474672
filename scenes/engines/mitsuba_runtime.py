"""Mitsuba start-up and mesh helpers shared by camera/ and render/.

drjit 1.5's LLVM backend aborts the process on libLLVM 15 (`Cannot select ... fminimum`), so a
usable libLLVM (>= 16) is found and named in DRJIT_LIBLLVM_PATH before mitsuba is imported.
Mesh creation/update lives here alone because Mitsuba 3.10 changes the Mesh API.
"""
import glob
import os
import re

import numpy as np

MIN_LLVM = 16
DEFAULT_VARIANT = "llvm_ad_rgb"
_LLVM_GLOBS = ("/usr/lib/x86_64-linux-gnu/libLLVM*.so*", "/usr/lib/aarch64-linux-gnu/libLLVM*.so*",
               "/usr/lib/llvm-*/lib/libLLVM*.so*", "/usr/local/lib/libLLVM*.so*", "/opt/homebrew/opt/llvm/lib/libLLVM*.dylib")


class BackendError(RuntimeError):
    pass


def _llvm_version(path):
    match = re.search(r"libLLVM[-.]?(\d+)", os.path.basename(path)) or re.search(r"llvm-(\d+)", path)
    return int(match.group(1)) if match else None


def find_libllvm():
    """Newest libLLVM >= MIN_LLVM on the usual paths, or None."""
    candidates = [(v, p) for pattern in _LLVM_GLOBS for p in glob.glob(pattern)
                  if (v := _llvm_version(p)) is not None and v >= MIN_LLVM]
    return max(candidates)[1] if candidates else None


def ensure_libllvm():
    current = os.environ.get("DRJIT_LIBLLVM_PATH")
    if current:
        version = _llvm_version(current)
        if not os.path.exists(current) or (version is not None and version < MIN_LLVM):
            raise BackendError(f"DRJIT_LIBLLVM_PATH={current} is missing or older than LLVM {MIN_LLVM}; "
                               "install Debian's libllvm19 (`apt-get install libllvm19`) and unset it")
        return current
    path = find_libllvm()
    if path is None:
        raise BackendError(
            f"no libLLVM >= {MIN_LLVM} found: drjit's LLVM (CPU) backend needs one and aborts on the "
            "default libLLVM 15. Fix: `apt-get install libllvm19` (./hsi does this), or pick a GPU "
            "variant with --variant cuda_ad_rgb.")
    os.environ["DRJIT_LIBLLVM_PATH"] = path
    return path


_initialised = None


def init_mitsuba(variant=DEFAULT_VARIANT, threads=None):
    """Import mitsuba with `variant`; returns the module. Threads must be set before any scene."""
    global _initialised
    if variant.startswith("llvm"):
        ensure_libllvm()
    import drjit as dr
    import mitsuba as mi

    if _initialised is None and threads:
        dr.set_thread_count(int(threads))
    if variant not in mi.variants():
        raise BackendError(f"Mitsuba variant '{variant}' is not available; have {mi.variants()}")
    try:
        mi.set_variant(variant)
    except (ImportError, RuntimeError) as exc:
        if variant.startswith("cuda"):
            raise BackendError(f"variant {variant} needs an NVIDIA GPU with its driver, and none is usable here "
                               f"({type(exc).__name__}); use --variant llvm_ad_rgb (CPU)") from None
        raise BackendError(f"cannot start Mitsuba variant {variant} ({type(exc).__name__}: {exc})") from None
    _initialised = variant
    return mi


def make_mesh(mi, name, vertices, faces, uv=None, normals=None, props=None):
    """A Mitsuba mesh from numpy arrays (vertices (V, 3), faces (F, 3), uv (V, 2) v-down)."""
    mesh = mi.Mesh(name, len(vertices), len(faces), props=props or mi.Properties(),
                   has_vertex_normals=normals is not None, has_vertex_texcoords=uv is not None)
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(np.ascontiguousarray(vertices, np.float32).ravel())
    params["faces"] = mi.UInt32(np.ascontiguousarray(faces, np.uint32).ravel())
    if uv is not None:
        params["vertex_texcoords"] = mi.Float(np.ascontiguousarray(uv, np.float32).ravel())
    if normals is not None:
        params["vertex_normals"] = mi.Float(np.ascontiguousarray(normals, np.float32).ravel())
    params.update()
    return mesh


def transform_param(mi, matrix):
    """A 4x4 numpy matrix as the Transform4f type the active variant's parameters take. JIT
    values are made opaque: a literal would be baked into every kernel that reads it, so each
    new frame's transform would recompile the ray kernels (bench/RESULTS.md)."""
    m = np.asarray(matrix, np.float64).tolist()
    if "scalar" in mi.variant():
        return mi.ScalarTransform4f(m)
    import drjit as dr

    transform = mi.Transform4f(m)
    dr.make_opaque(transform)
    return transform


def scalar_transform(mi, matrix):
    """Scene-description transforms (load_dict) are always scalar."""
    return mi.ScalarTransform4f(np.asarray(matrix, np.float64).tolist())


def mitsuba_uv(part):
    """Mitsuba's texture v runs down the image; OBJ/glTF-loaded UVs here run up."""
    return None if part.uv is None else np.stack([part.uv[:, 0], 1.0 - part.uv[:, 1]], 1)


def concatenate_meshes(meshes):
    """[(vertices (V, 3), faces (F, 3))] -> one mesh: vertices float32, faces uint32 with global
    vertex ids, and the first face of each input (uint32)."""
    if not meshes:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32), np.zeros(0, np.uint32)
    vertex_offsets = np.cumsum([0] + [len(v) for v, _ in meshes[:-1]])
    first_face = np.cumsum([0] + [len(f) for _, f in meshes[:-1]]).astype(np.uint32)
    vertices = np.concatenate([v for v, _ in meshes]).astype(np.float32)
    faces = np.concatenate([f + o for (_, f), o in zip(meshes, vertex_offsets)]).astype(np.uint32)
    return vertices, faces, first_face


def set_mesh_vertices(mi, params, key, vertices, normals=None):
    """Stage new vertex positions (and normals) for `params.update()`."""
    params[f"{key}.vertex_positions"] = mi.Float(np.ascontiguousarray(vertices, np.float32).ravel())
    if normals is not None:
        params[f"{key}.vertex_normals"] = mi.Float(np.ascontiguousarray(normals, np.float32).ravel())
