"""What is where at frame t: the per-frame world state every stage reads.

Static geometry is held once, in object space, with its transform; only transforms and the
body's vertices change per frame. The body is evaluated in blocks of frames and cached.
"""
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from scenes.body.body_model import BodyModel
from scenes.conventions import transform_points, transform_vectors
from scenes.engines.mitsuba_runtime import DEFAULT_VARIANT
from scenes.errors import InputError
from scenes.sequence.manifest import Instance, Sequence
from scenes.sequence.motion import params_at

from .engines.ray_scenes import RayScenes
from .human_surface import SurfaceState, body_surface, character_surface

BODY_BLOCK = 16  # frames evaluated together (and cached, two blocks) by the body model


@dataclass
class BodyState:
    """World frame, metres, z-up: vertices (V, 3), joints (55, 3), normals (V, 3), float32."""
    vertices: np.ndarray
    joints: np.ndarray
    normals: np.ndarray


@dataclass
class FrameState:
    frame: int
    part_transforms: dict      # instance id -> (P, 4, 4) world-from-part
    body: BodyState | None     # the SMPL-X body: what the labels are of
    surface: SurfaceState | None = None  # the human as rendered (the body, or its character)


class SceneAssembler:
    """The per-frame scene state every stage reads: instance part transforms, the posed body
    (vertices, normals, joints) and the frame's state, built from a Sequence (the body model
    loaded once)."""
    def __init__(self, sequence: Sequence, body_model: BodyModel | None = None):
        self.sequence = sequence
        self._body_model = body_model
        self._cache = {}  # block index -> (vertices, joints, normals) world frame
        self._ray_scenes = {}  # variant -> RayScenes

    @property
    def instances(self) -> list[Instance]:
        return self.sequence.instances

    @property
    def frames(self):
        return self.sequence.frames

    @cached_property
    def body_model(self) -> BodyModel | None:
        if self.sequence.human is None:
            return None
        model = self._body_model or BodyModel.load(self.sequence.human.model_path)
        self._check_motion_fits(model)
        return model

    def _check_motion_fits(self, model):
        """Shape/expression coefficients beyond what the model file has would be dropped (or
        crash the blend shapes): an error naming the motion file instead."""
        human = self.sequence.human
        where = self.sequence.path.parent / self.sequence.manifest.human.motion
        limits = {"betas": model.shape_dirs.shape[-1], "expression": model.expr_dirs.shape[-1]}
        for key, limit in limits.items():
            value = human.params.get(key)
            if value is None:
                continue
            width = value.shape[-1]
            if width > limit:
                raise InputError(f"has {width} coefficients but the model {human.model_path.name} has {limit}",
                                 file=where, field=key)

    def forget_bodies(self):
        """Drop the cached body (and character) blocks; the next access evaluates them again."""
        self._cache.clear()
        self.__dict__.pop("_surface_cache", None)

    def ray_scenes(self, variant=DEFAULT_VARIANT):
        """The exact-ray scenes of this sequence (scenes.engines.ray_scenes), built once per
        variant and shared by the camera planner, keypoints and renderer: every copy is another
        static BVH build and, as Dr.Jit traces every registered shape into each call, a slower
        path tracer. Each user moves it to its frame (set_frame) before casting."""
        if variant not in self._ray_scenes:
            self._ray_scenes[variant] = RayScenes(self, variant)
        return self._ray_scenes[variant]

    def instance(self, name_or_id):
        """The instance of this id or name (KeyError when there is none)."""
        for inst in self.instances:
            if inst.name == name_or_id or inst.id == name_or_id:
                return inst
        raise KeyError(name_or_id)

    def _block(self, index):
        if index not in self._cache:
            if len(self._cache) >= 2:  # sequential access needs the current block and one more
                self._cache.pop(next(iter(self._cache)))
            window = slice(index * BODY_BLOCK, min((index + 1) * BODY_BLOCK, self.frames))
            out = self.body_model.forward(**self._model_kwargs(self._params(window)))
            m = self.sequence.human.model_to_world
            self._cache[index] = (
                transform_points(m, out.vertices).astype(np.float32),
                transform_points(m, out.joints).astype(np.float32),
                transform_vectors(m, out.normals).astype(np.float32),
            )
        return self._cache[index]

    def body(self, frame: int) -> BodyState | None:
        """The posed SMPL-X body at frame t (vertices, normals, joints), or None without a
        human."""
        if self.sequence.human is None:
            return None
        if not 0 <= frame < self.frames:
            raise IndexError(f"frame {frame} outside 0..{self.frames - 1}")
        v, j, n = self._block(frame // BODY_BLOCK)
        k = frame % BODY_BLOCK
        return BodyState(v[k], j[k], n[k])

    def _params(self, frames):
        human = self.sequence.human
        return {k: (v if k == "betas" else v[frames]) for k, v in human.params.items()}

    def _model_kwargs(self, p):
        human = self.sequence.human
        return dict(global_orient=p["global_orient"], body_pose=p["body_pose"],
                    left_hand_pose=p["left_hand_pose"], right_hand_pose=p["right_hand_pose"],
                    transl=p["transl"], betas=p["betas"], jaw_pose=p.get("jaw_pose"),
                    leye_pose=p.get("leye_pose"), reye_pose=p.get("reye_pose"),
                    expression=p.get("expression"), use_pca=human.use_pca, flat_hand_mean=human.flat_hand_mean)

    def body_joints(self, frames=None) -> np.ndarray:
        """(T, 55, 3) world joints for the given frames (default: all), without skinning the mesh."""
        frames = np.arange(self.frames) if frames is None else np.asarray(list(frames))
        joints = self.body_model.joints(**self._model_kwargs(self._params(frames)))
        return transform_points(self.sequence.human.model_to_world, joints).astype(np.float32)

    def bodies(self, frames) -> list:
        """BodyState for an arbitrary set of frames, evaluated in one batch (e.g. keyframes)."""
        frames = np.asarray(list(frames))
        out = self.body_model.forward(**self._model_kwargs(self._params(frames)))
        m = self.sequence.human.model_to_world
        v, j, n = (transform_points(m, out.vertices), transform_points(m, out.joints),
                   transform_vectors(m, out.normals))
        return [BodyState(v[i].astype(np.float32), j[i].astype(np.float32), n[i].astype(np.float32))
                for i in range(len(frames))]

    @cached_property
    def character(self):
        """The human's rigged character (scenes/character/driver.py), or None: the SMPL-X body is
        what is rendered."""
        human = self.sequence.human
        if human is None or human.character is None:
            return None
        from scenes.character.driver import CharacterDriver

        return CharacterDriver(human.character, self.body_model.rest_joints(human.params["betas"]))

    @cached_property
    def human_surface(self):
        """What is rendered as the human (scenes/human_surface.py), or None without one."""
        if self.sequence.human is None:
            return None
        if self.character is None:
            return body_surface(self.body_model)
        return character_surface(self.character, self.body_model, self.sequence.human.params["betas"])

    def surface(self, t: int) -> SurfaceState | None:
        """The human as rendered at frame t (world, float32), or None without one."""
        if self.sequence.human is None:
            return None
        if self.character is None:
            body = self.body(t)
            return SurfaceState(body.vertices, body.normals)
        index = t // BODY_BLOCK  # posed a block of frames at a time, as the body is
        cache = self.__dict__.setdefault("_surface_cache", {})
        if index not in cache:
            if len(cache) >= 2:
                cache.pop(next(iter(cache)))
            cache[index] = self.surfaces(range(index * BODY_BLOCK, min((index + 1) * BODY_BLOCK, self.frames)))
        return cache[index][t % BODY_BLOCK]

    def surfaces(self, frames) -> list:
        """SurfaceState for a set of frames, evaluated in one batch (the planner's keyframes)."""
        if self.character is None:
            return [SurfaceState(b.vertices, b.normals) for b in self.bodies(frames)]
        posed = np.stack([np.concatenate(vertices) for vertices, _ in self.posed_character(frames)])
        normals = self.human_surface.normals(posed)
        return [SurfaceState(v, n) for v, n in zip(posed, normals)]

    def _surface_between(self, params):
        """The character at interpolated parameters (motion blur's sub-frames)."""
        world_rot, joints = self.body_model.joint_frames(**self._model_kwargs(params))
        m = self.sequence.human.model_to_world
        posed, = self.character.pose(world_rot, joints)
        vertices = transform_points(m, np.concatenate(posed.vertices)).astype(np.float32)
        return SurfaceState(vertices, self.human_surface.normals(vertices[None])[0])

    def character_joints(self, frames):
        """(T, K, 3) world positions of the character's joints at these frames (no skinning)."""
        frames = np.asarray(list(frames))
        world_rot, joints = self.body_model.joint_frames(**self._model_kwargs(self._params(frames)))
        _, rig = self.character.retarget.pose(world_rot, joints)
        return transform_points(self.sequence.human.model_to_world, rig).astype(np.float32)

    def posed_character(self, frames):
        """[(list of mesh vertices (V, 3), rig joints (K, 3))] in the world frame, float32, at
        these frames: the character the motion drives (labels stay the SMPL-X body's)."""
        frames = np.asarray(list(frames))
        world_rot, joints = self.body_model.joint_frames(**self._model_kwargs(self._params(frames)))
        m = self.sequence.human.model_to_world
        return [([transform_points(m, v).astype(np.float32) for v in posed.vertices],
                 transform_points(m, posed.joints).astype(np.float32))
                for posed in self.character.pose(world_rot, joints)]

    def frame(self, t: int) -> FrameState:
        """Frame t's scene state: every instance's part transforms and the body."""
        if not 0 <= t < self.frames:
            raise IndexError(f"frame {t} outside 0..{self.frames - 1}")
        transforms = {inst.id: inst.part_transforms(t) for inst in self.instances}
        body = self.body(t)
        surface = None if body is None else (SurfaceState(body.vertices, body.normals) if self.character is None
                                              else self.surface(t))
        return FrameState(t, transforms, body, surface)

    def frame_at(self, time: float) -> FrameState:
        """The world at a time between frames (motion blur's sub-frames), in frame units; an
        integer time is frame(t), bit for bit. Poses are interpolated (scenes/subframe.py)."""
        t0 = int(np.floor(time))
        alpha = float(time - t0)
        if alpha == 0.0:
            return self.frame(t0)
        if not 0 <= t0 < self.frames - 1:
            raise IndexError(f"time {time} outside 0..{self.frames - 1}")
        transforms = {inst.id: inst.part_transforms_between(t0, alpha) for inst in self.instances}
        body = surface = None
        if self.sequence.human is not None:
            params = params_at(self.sequence.human.params, [time], self.sequence.human.use_pca)
            out = self.body_model.forward(**self._model_kwargs(params))
            m = self.sequence.human.model_to_world
            body = BodyState(transform_points(m, out.vertices)[0].astype(np.float32),
                             transform_points(m, out.joints)[0].astype(np.float32),
                             transform_vectors(m, out.normals)[0].astype(np.float32))
            surface = SurfaceState(body.vertices, body.normals) if self.character is None else \
                self._surface_between(params)
        return FrameState(t0, transforms, body, surface)

    def world_parts(self, t: int):
        """Yield (instance, part, world vertices (V, 3)) at frame t — for exporters and tests."""
        for inst in self.instances:
            mats = inst.part_transforms(t)
            for part, m in zip(inst.parts, mats):
                yield inst, part, transform_points(m, part.vertices)
