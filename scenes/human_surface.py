"""What is rendered as the human: the SMPL-X body itself, or the rigged character its motion
drives (scenes/character/). Every renderer and ground-truth pass reads the human's geometry
from here; the labels (keypoints, SMPL-X parameters, contact) stay the SMPL-X body's.

A character's meshes are one surface here (their faces offset into one vertex array, in the
file's mesh order): `pieces` says which vertices and faces each mesh holds, for its material.
Each surface vertex carries its SMPL-X body part (the body: its skinning's; a character: its
largest skin weight's bone, through the bone map) and the SMPL-X vertex under it (a character:
the nearest body vertex with both in the rest pose), through which per-body-vertex labels
(contact) reach the character's pixels."""
from dataclasses import dataclass

import numpy as np
import scipy.sparse

from scenes import exact_math
from scenes.body.body_model import area_weighted_normals
from scenes.importers.safe_images import decode_image_bytes, open_image_bytes


@dataclass
class SurfaceState:
    """The human as rendered at one frame: world frame, float32."""
    vertices: np.ndarray
    normals: np.ndarray


@dataclass
class HumanSurface:
    faces: np.ndarray          # (F, 3) into the surface's vertices
    vertex_part: np.ndarray    # (V,) SMPL-X part id (1-based, as BodyModel.vertex_part)
    smplx_vertex: np.ndarray | None  # (V,) the SMPL-X vertex under each (None: the body itself)
    pieces: list               # [(mesh, vertex slice, face slice)] of a character; [] for the body
    uv: np.ndarray | None = None          # (V, 2) the character's texture coordinates (v down), where it has them
    face_piece: np.ndarray | None = None  # (F,) which piece each face is of
    opaque: dict | None = None            # {piece: (H, W) bool}: alpha-tested pieces' opaque texels
    # Several people are one surface (crowd_surface): which person each vertex and face is of,
    # and each person's vertex and face ranges. One person: all zeros, one range each.
    vertex_person: np.ndarray | None = None
    face_person: np.ndarray | None = None
    person_vertices: list | None = None   # [slice] per person
    person_faces: list | None = None

    def label_index(self, label_counts):
        """(V,) index into the people's per-SMPL-X-vertex labels concatenated in person order
        (label_counts: each person's SMPL-X vertex count): a surface vertex's own body vertex."""
        offsets = np.concatenate([[0], np.cumsum(label_counts)[:-1]]).astype(np.int64)
        local = np.arange(self.vertex_count) if self.smplx_vertex is None else self.smplx_vertex
        if self.person_vertices is not None and self.smplx_vertex is None:
            local = local - np.repeat([sl.start for sl in self.person_vertices],
                                      [sl.stop - sl.start for sl in self.person_vertices])
        return local + offsets[self.vertex_person]

    def holes(self, prim, bary):
        """Whether hits (face, Mitsuba barycentrics (u, v)) fall on a transparent texel of an
        alpha-tested piece (glTF MASK: alpha below its cutoff; BLEND: below one half)."""
        out = np.zeros(len(prim), bool)
        if not self.opaque:
            return out
        pieces = self.face_piece[prim]
        for piece, opaque in self.opaque.items():
            on = np.flatnonzero(pieces == piece)
            if not len(on):
                continue
            corners = self.uv[self.faces[prim[on]]]                      # (n, 3, 2)
            u, v = bary[on, 0], bary[on, 1]
            uv = corners[:, 0] * (1 - u - v)[:, None] + corners[:, 1] * u[:, None] + corners[:, 2] * v[:, None]
            h, w = opaque.shape
            x = np.floor(np.mod(uv[:, 0], 1.0) * w).astype(np.int64).clip(0, w - 1)  # glTF's REPEAT wrap
            y = np.floor(np.mod(uv[:, 1], 1.0) * h).astype(np.int64).clip(0, h - 1)
            out[on] = ~opaque[y, x]
        return out

    @property
    def is_body(self):
        return self.smplx_vertex is None

    @property
    def vertex_count(self):
        return len(self.vertex_part)

    def incidence(self):
        """(V, F) sparse vertex-face incidence (exact_math's sparse rows), built once."""
        cached = getattr(self, "_incidence", None)
        if cached is None:
            rows = self.faces.ravel()
            cols = np.repeat(np.arange(len(self.faces)), 3)
            cached = exact_math.sparse_rows(scipy.sparse.csr_matrix((np.ones(len(rows), np.float32), (rows, cols)),
                                                                    shape=(self.vertex_count, len(self.faces))))
            self._incidence = cached
        return cached

    def normals(self, vertices):
        """(T, V, 3) area-weighted unit vertex normals of (T, V, 3) vertices, as the body's."""
        return area_weighted_normals(self.faces, self.incidence(), vertices)


def body_surface(body_model):
    return _one_person(HumanSurface(np.asarray(body_model.faces), body_model.vertex_part.astype(np.uint32), None, []))


def _one_person(surface):
    surface.vertex_person = np.zeros(surface.vertex_count, np.int64)
    surface.face_person = np.zeros(len(surface.faces), np.int64)
    surface.person_vertices = [slice(0, surface.vertex_count)]
    surface.person_faces = [slice(0, len(surface.faces))]
    return surface


def crowd_surface(surfaces):
    """Several people's surfaces as one (faces offset into one vertex array, in person order):
    what the ray scenes trace. One person: its own surface, unchanged."""
    if len(surfaces) == 1:
        return surfaces[0]
    v_start = np.concatenate([[0], np.cumsum([s.vertex_count for s in surfaces])]).astype(np.int64)
    f_start = np.concatenate([[0], np.cumsum([len(s.faces) for s in surfaces])]).astype(np.int64)
    bodies = all(s.is_body for s in surfaces)
    uv, face_piece, opaque, pieces, piece_base = [], [], {}, [], 0
    for k, s in enumerate(surfaces):
        uv.append(s.uv if s.uv is not None else np.zeros((s.vertex_count, 2)))
        face_piece.append(np.full(len(s.faces), -1) if s.face_piece is None else s.face_piece + piece_base)
        for piece, mask in (s.opaque or {}).items():
            opaque[piece + piece_base] = mask
        for mesh, vs, fs in s.pieces:
            pieces.append((mesh, slice(vs.start + v_start[k], vs.stop + v_start[k]),
                           slice(fs.start + f_start[k], fs.stop + f_start[k])))
        piece_base += len(s.pieces)
    return HumanSurface(
        faces=np.concatenate([s.faces + v_start[k] for k, s in enumerate(surfaces)]).astype(np.int64),
        vertex_part=np.concatenate([s.vertex_part for s in surfaces]).astype(np.uint32),
        smplx_vertex=None if bodies else np.concatenate(
            [np.arange(s.vertex_count) if s.is_body else s.smplx_vertex for s in surfaces]).astype(np.int64),
        pieces=pieces, uv=np.concatenate(uv), face_piece=np.concatenate(face_piece), opaque=opaque or None,
        vertex_person=np.repeat(np.arange(len(surfaces)), [s.vertex_count for s in surfaces]),
        face_person=np.repeat(np.arange(len(surfaces)), [len(s.faces) for s in surfaces]),
        person_vertices=[slice(int(v_start[k]), int(v_start[k + 1])) for k in range(len(surfaces))],
        person_faces=[slice(int(f_start[k]), int(f_start[k + 1])) for k in range(len(surfaces))])


def crowd_state(states):
    """The people's SurfaceStates at one frame as the crowd surface's (one person: its own)."""
    if len(states) == 1:
        return states[0]
    return SurfaceState(np.concatenate([s.vertices for s in states]), np.concatenate([s.normals for s in states]))


def character_surface(driver, body_model, betas):
    """The character's meshes as one surface, with each vertex's part and SMPL-X vertex."""
    from scipy.spatial import cKDTree

    faces, parts, pieces, start, face_start = [], [], [], 0, 0
    uv, face_piece, opaque = [], [], {}
    for k, (mesh, part) in enumerate(zip(driver.meshes, driver.parts)):
        count = len(mesh.vertices)
        faces.append(mesh.faces + start)
        parts.append(part)
        pieces.append((mesh, slice(start, start + count), slice(face_start, face_start + len(mesh.faces))))
        uv.append(mesh.uv if mesh.uv is not None else np.zeros((count, 2)))
        face_piece.append(np.full(len(mesh.faces), k))
        mask = alpha_opaque(mesh.material) if mesh.uv is not None else None
        if mask is not None:
            opaque[k] = mask
        start += count
        face_start += len(mesh.faces)
    rest_body = body_model.forward(global_orient=np.zeros((1, 3)), body_pose=np.zeros((1, 63)),
                                   left_hand_pose=np.zeros((1, 45)), right_hand_pose=np.zeros((1, 45)),
                                   transl=np.zeros((1, 3)), betas=betas, with_normals=False).vertices[0]
    rest = driver.pose(np.tile(np.eye(3), (1, 55, 1, 1)), body_model.rest_joints(betas)[None])[0]
    _, nearest = cKDTree(rest_body).query(np.concatenate(rest.vertices))
    return _one_person(HumanSurface(np.concatenate(faces).astype(np.int64), np.concatenate(parts).astype(np.uint32),
                                    nearest.astype(np.int64), pieces, np.concatenate(uv), np.concatenate(face_piece),
                                    opaque))


def alpha_opaque(material):
    """(H, W) bool of the texels an alpha-tested material keeps (MASK: alpha >= its cutoff;
    BLEND: alpha >= 0.5, the one rule the exact ground truth can follow), or None when opaque."""
    if material.alpha_mode not in ("MASK", "BLEND") or material.texture is None:
        return None
    field = f"human.character: base colour texture of material '{material.name}'"
    if "A" not in open_image_bytes(material.texture, file=material.source, field=field).getbands():
        return None
    alpha = decode_image_bytes(material.texture, "RGBA", file=material.source, field=field)[..., 3] / 255.0 * float(material.base_color[3])
    return alpha >= (material.alpha_cutoff if material.alpha_mode == "MASK" else 0.5)
