"""Articulated objects from URDF (yourdfpy): link meshes and per-frame forward kinematics."""
import contextlib
import logging
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
from scipy.spatial.transform import Rotation

from scenes import exact_math
from scenes.errors import InputError
from scenes.importers.meshes import MeshPart, load_mesh_parts

LIMIT_TOLERANCE = 1e-6


def _check_xml(path):
    """One clear line for a URDF that is not XML (yourdfpy's own message says nothing useful)."""
    try:
        root = ElementTree.parse(path).getroot()
    except ElementTree.ParseError as exc:
        line, column = exc.position
        raise InputError(f"URDF is not valid XML (line {line}, column {column + 1}: "
                         f"{str(exc).split(':')[0]})", file=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read URDF ({exc})", file=path) from None
    if root.tag != "robot":
        raise InputError(f"URDF's root element is <{root.tag}>, expected <robot>", file=path)


@contextlib.contextmanager
def _quiet(logger_name):
    logger = logging.getLogger(logger_name)
    previous = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        logger.setLevel(previous)


class ArticulatedModel:
    """A URDF's visual meshes and a vectorised-by-frame forward kinematics."""

    def __init__(self, urdf_path):
        import yourdfpy

        self.path = Path(urdf_path)
        if not self.path.is_file():
            raise InputError("URDF file not found", file=self.path)
        _check_xml(self.path)
        try:
            # Meshes are loaded here, not by yourdfpy: its loader merges multi-material OBJs into
            # one mesh and drops their textures.
            with _quiet("yourdfpy"):  # it logs its own parse errors before raising
                self.urdf = yourdfpy.URDF.load(str(self.path), build_scene_graph=True, load_meshes=False)
        except Exception as exc:
            raise InputError(f"cannot parse URDF ({type(exc).__name__}: {exc})", file=self.path) from None
        links = {link.name for link in self.urdf.robot.links}
        for joint in self.urdf.robot.joints:  # yourdfpy defers these to a graph error at FK time
            for role, link in (("parent", joint.parent), ("child", joint.child)):
                if link not in links:
                    raise InputError(f"joint '{joint.name}' names {role} link '{link}', which the URDF does not define",
                                     file=self.path, field=joint.name)
        self.joint_names = list(self.urdf.actuated_joint_names)
        self.limits = {}
        for name in self.joint_names:
            limit = self.urdf.joint_map[name].limit
            lo = -np.inf if limit is None or limit.lower is None else limit.lower
            hi = np.inf if limit is None or limit.upper is None else limit.upper
            self.limits[name] = (lo, hi)
        self.parts: list[MeshPart] = []
        self._part_links = []    # link name of each part
        self._part_offsets = []  # link-from-part: visual origin · scale · the file's node transform
        for link in self.urdf.robot.links:
            for visual in link.visuals:
                mesh = visual.geometry.mesh if visual.geometry is not None else None
                if mesh is None:
                    continue
                origin = np.eye(4) if visual.origin is None else np.asarray(visual.origin)
                scale = np.eye(4)
                if mesh.scale is not None:
                    scale[:3, :3] = np.diag(np.broadcast_to(np.asarray(mesh.scale, float), 3))
                for part in load_mesh_parts(self._resolve(mesh.filename)):
                    part.name = f"{link.name}/{part.name}"
                    self.parts.append(part)
                    self._part_links.append(link.name)
                    self._part_offsets.append(exact_math.matmul(exact_math.matmul(origin, scale), part.node_transform))
                    part.node_transform = np.eye(4)
        if not self.parts:
            raise InputError("URDF has no visual meshes", file=self.path)
        self._joint_order = self._joints_parent_first()

    def _joints_parent_first(self):
        children = {}
        for joint in self.urdf.robot.joints:
            children.setdefault(joint.parent, []).append(joint)
        order, stack = [], [self.urdf.base_link]
        while stack:
            for joint in children.get(stack.pop(), []):
                order.append(joint)
                stack.append(joint.child)
        return order

    def _resolve(self, filename):
        name = filename.replace("package://", "").replace("file://", "")
        path = Path(name) if Path(name).is_absolute() else self.path.parent / name
        if not path.is_file():
            raise InputError(f"URDF mesh '{filename}' not found", file=path)
        return path

    def check_limits(self, joint_values: dict, file=None):
        for name, values in joint_values.items():
            if name not in self.limits:
                raise InputError(f"URDF has no actuated joint '{name}' (has {self.joint_names})",
                                 file=file, field=name)
            lo, hi = self.limits[name]
            bad = np.flatnonzero((values < lo - LIMIT_TOLERANCE) | (values > hi + LIMIT_TOLERANCE))
            if len(bad):
                raise InputError(f"joint value {values[bad[0]]:.4f} outside the URDF limits [{lo}, {hi}]",
                                 file=file, field=name, frame=int(bad[0]))

    def link_transforms(self, cfg: dict) -> dict:
        """base-from-link (4, 4) of every link for joint values `cfg` (name -> value): yourdfpy's
        joints composed parent first, as its forward kinematics does (origin · motion), but
        with fixed-order products (scenes/exact_math.py): its own go through BLAS, whose bits
        depend on the CPU kernel."""
        out = {self.urdf.base_link: np.eye(4)}
        for joint in self._joint_order:
            origin = np.eye(4) if joint.origin is None else np.asarray(joint.origin, np.float64)
            q = self._joint_value(joint, cfg)
            motion = np.eye(4)
            if joint.type in ("revolute", "continuous", "prismatic"):
                axis = np.asarray(joint.axis, np.float64)
                axis = axis / exact_math.norm(axis)
                if joint.type == "prismatic":
                    motion[:3, 3] = q * axis
                else:
                    motion[:3, :3] = Rotation.from_rotvec(q * axis).as_matrix()
            out[joint.child] = exact_math.matmul(out[joint.parent], exact_math.matmul(origin, motion))
        return out

    def _joint_value(self, joint, cfg):
        if joint.mimic is not None:  # as yourdfpy: a mimic of a non-actuated joint sits at its offset
            source = cfg.get(joint.mimic.joint, 0.0) if joint.mimic.joint in self.joint_names else 0.0
            multiplier = 1.0 if joint.mimic.multiplier is None else joint.mimic.multiplier
            offset = 0.0 if joint.mimic.offset is None else joint.mimic.offset
            return float(source) * multiplier + offset
        return float(cfg.get(joint.name, 0.0))

    def part_transforms(self, joint_values: dict, frames: int) -> np.ndarray:
        """(frames, P, 4, 4): object-from-part transform of each visual part per frame."""
        out = np.empty((frames, len(self.parts), 4, 4))
        keys = np.stack([np.asarray(joint_values.get(j, np.zeros(frames)), np.float64)
                         for j in self.joint_names], axis=1) if self.joint_names else np.zeros((frames, 0))
        # Frames with equal joint values share FK: most objects rest most of the time.
        unique, inverse = np.unique(keys, axis=0, return_inverse=True)
        offsets = np.stack(self._part_offsets)
        for row, cfg in enumerate(unique):
            links = self.link_transforms(dict(zip(self.joint_names, cfg)))
            out[inverse.reshape(-1) == row] = exact_math.matmul(np.stack([links[n] for n in self._part_links]), offsets)
        return out
