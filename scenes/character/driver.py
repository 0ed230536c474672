"""A manifest's `human.character` made ready to pose: the skin loaded, its bones mapped, the
retargeting set up against the sequence's SMPL-X rest skeleton (its betas); per frame, the
posed meshes in the SMPL-X model frame, each vertex with its SMPL-X body part (the bone of its
largest skin weight, through the bone map; a bone that maps to no joint counts as its nearest
mapped ancestor)."""
from dataclasses import dataclass

import numpy as np

from scenes.body.smplx_layout import JOINT_TO_PART

from .bone_maps import detect_bone_map
from .gltf_skin import load_skin
from .retarget import Retarget
from .skinning import dominant_joint


@dataclass
class PosedCharacter:
    """One frame: each mesh's vertices (V, 3) in the SMPL-X model frame, and the rig's joints."""
    vertices: list
    joints: np.ndarray


class CharacterDriver:
    def __init__(self, spec, rest_joints, body_feet=None, up_axis=None):
        """spec: the Human's `character` {file, skin, bones, fit}; rest_joints (55, 3): the SMPL-X
        rest skeleton of the sequence's betas; body_feet: its rest foot vertices (BodyModel.rest_feet),
        where the rig's soles are kept; up_axis: the world's up in the model frame."""
        self.spec = spec
        self.skin = load_skin(spec["file"], spec.get("skin"))
        self.bone_map, self.convention = detect_bone_map(self.skin, spec.get("bones"))
        self.retarget = Retarget(self.skin, self.bone_map, rest_joints, spec.get("fit", "skeleton"), body_feet,
                                 up_axis)
        self.parts = [self._vertex_parts(mesh) for mesh in self.skin.meshes]

    @property
    def meshes(self):
        return self.skin.meshes

    def _vertex_parts(self, mesh):
        joint_of = self.retarget.joint_of
        parents = self.skin.parents
        joint_of_bone = np.zeros(len(parents), np.int64)
        for k in range(len(parents)):
            a = k
            while a >= 0 and a not in joint_of:
                a = parents[a]
            joint_of_bone[k] = joint_of[a] if a >= 0 else 0  # above the pelvis: the pelvis's
        return JOINT_TO_PART[joint_of_bone[dominant_joint(mesh)]]

    def pose(self, world_rot, joints):
        """[PosedCharacter] for frames of SMPL-X joint rotations (T, 55, 3, 3) and positions."""
        matrices, rig_joints = self.retarget.pose(world_rot, joints)
        per_mesh = self.retarget.skinned(matrices)
        return [PosedCharacter([v[t] for v in per_mesh], rig_joints[t]) for t in range(len(matrices))]

    def record(self):
        """What meta.json says of the character: file, convention, fit, bones mapped, scale."""
        return {"file": str(self.spec["file"]), "convention": self.convention, "fit": self.retarget.fit,
                "bones_mapped": len(self.bone_map), "scale": self.retarget.scale}
