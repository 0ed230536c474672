"""Articulated objects from URDF (yourdfpy): link meshes and per-frame forward kinematics."""
from pathlib import Path

import numpy as np

from .errors import InputError
from .meshes import MeshPart, _part_from_trimesh

LIMIT_TOLERANCE = 1e-6


class ArticulatedModel:
    """A URDF's visual meshes and a vectorised-by-frame forward kinematics."""

    def __init__(self, urdf_path):
        import yourdfpy

        self.path = Path(urdf_path)
        if not self.path.is_file():
            raise InputError("URDF file not found", file=self.path)
        try:
            self.urdf = yourdfpy.URDF.load(str(self.path), build_scene_graph=True, load_meshes=True)
        except Exception as exc:
            raise InputError(f"cannot parse URDF ({type(exc).__name__}: {exc})", file=self.path) from None
        self.joint_names = list(self.urdf.actuated_joint_names)
        self.limits = {}
        for name in self.joint_names:
            limit = self.urdf.joint_map[name].limit
            lo = -np.inf if limit is None or limit.lower is None else limit.lower
            hi = np.inf if limit is None or limit.upper is None else limit.upper
            self.limits[name] = (lo, hi)
        scene = self.urdf.scene
        self._geometry_nodes = list(scene.graph.nodes_geometry)
        self.parts: list[MeshPart] = []
        for node in self._geometry_nodes:
            _, geometry_name = scene.graph[node]
            part = _part_from_trimesh(node, scene.geometry[geometry_name], self.path)
            if part is not None:
                self.parts.append(part)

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

    def part_transforms(self, joint_values: dict, frames: int) -> np.ndarray:
        """(frames, P, 4, 4): object-from-part transform of each visual part per frame."""
        out = np.empty((frames, len(self.parts), 4, 4))
        names = [p.name for p in self.parts]
        # Frames with equal joint values share FK: most objects rest most of the time.
        keys = np.stack([np.asarray(joint_values.get(j, np.zeros(frames)), np.float64)
                         for j in self.joint_names], axis=1) if self.joint_names else np.zeros((frames, 0))
        unique, inverse = np.unique(keys, axis=0, return_inverse=True)
        for row, cfg in enumerate(unique):
            self.urdf.update_cfg(dict(zip(self.joint_names, cfg)))
            graph = self.urdf.scene.graph
            mats = np.stack([graph.get(name)[0] for name in names])
            out[inverse.reshape(-1) == row] = mats
        return out
