"""The people of a sequence, one Person each: its SMPL-X body posed per frame (evaluated in
blocks of frames and cached), its rigged character when it has one, and its surface as
rendered. The assembler holds them in the manifest's order; the followed one is B.7's."""
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from scenes import exact_math

from scenes.body.smplx_layout import JOINT_INDEX
from scenes.conventions import transform_points, transform_vectors
from scenes.errors import InputError
from scenes.io_utils import check_stop
from scenes.sequence.motion import params_at

from .human_surface import SurfaceState, body_surface, character_surface

BODY_BLOCK = 16  # frames evaluated together (and cached, two blocks) by the body model
HAND_JOINTS = ("left_wrist", "right_wrist")


@dataclass
class BodyState:
    """World frame, metres, z-up: vertices (V, 3), joints (55, 3), normals (V, 3), float32."""
    vertices: np.ndarray
    joints: np.ndarray
    normals: np.ndarray


class Person:
    """One human of the sequence (scenes/sequence/manifest.Human) as posed per frame."""

    def __init__(self, human, frames, load_model):
        """load_model(path) -> BodyModel: the assembler's, so people sharing a model file share it."""
        self.human = human
        self.frames = frames
        self._load_model = load_model
        self._cache = {}  # block index -> (vertices, joints, normals) world frame
        self._surface_cache = {}

    @property
    def id(self):
        return self.human.id

    @property
    def name(self):
        return self.human.name

    @cached_property
    def body_model(self):
        model = self._load_model(self.human.model_path)
        if self.human.v_template is not None:  # GRAB: the subject's own template, not betas
            model = model.with_template(self.human.v_template, self.human.motion_path)
        self._check_motion_fits(model)
        return model

    def _check_motion_fits(self, model):
        """Shape/expression coefficients beyond what the model file has would be dropped (or
        crash the blend shapes): an error naming the motion file instead."""
        limits = {"betas": model.shape_dirs.shape[-1], "expression": model.expr_dirs.shape[-1]}
        for key, limit in limits.items():
            value = self.human.params.get(key)
            if value is None:
                continue
            width = value.shape[-1]
            if width > limit:
                raise InputError(f"has {width} coefficients but the model {self.human.model_path.name} has {limit}",
                                 file=self.human.motion_path, field=key)

    def forget(self):
        """Drop the cached body (and character) blocks."""
        self._cache.clear()
        self._surface_cache.clear()

    # -- the SMPL-X body: what the labels are of ----------------------------------------------
    def _params(self, frames):
        return {k: (v if k == "betas" else v[frames]) for k, v in self.human.params.items()}

    def model_kwargs(self, p):
        human = self.human
        return dict(global_orient=p["global_orient"], body_pose=p["body_pose"],
                    left_hand_pose=p["left_hand_pose"], right_hand_pose=p["right_hand_pose"],
                    transl=p["transl"], betas=p["betas"], jaw_pose=p.get("jaw_pose"),
                    leye_pose=p.get("leye_pose"), reye_pose=p.get("reye_pose"),
                    expression=p.get("expression"), use_pca=human.use_pca, flat_hand_mean=human.flat_hand_mean)

    def _world(self, out):
        m = self.human.model_to_world
        return (transform_points(m, out.vertices).astype(np.float32), transform_points(m, out.joints).astype(np.float32),
                transform_vectors(m, out.normals).astype(np.float32))

    def _block(self, index):
        if index not in self._cache:
            check_stop()
            if len(self._cache) >= 2:  # sequential access needs the current block and one more
                self._cache.pop(next(iter(self._cache)))
            window = slice(index * BODY_BLOCK, min((index + 1) * BODY_BLOCK, self.frames))
            self._cache[index] = self._world(self.body_model.forward(**self.model_kwargs(self._params(window))))
        return self._cache[index]

    def body(self, frame: int) -> BodyState:
        """The posed SMPL-X body at frame t (vertices, normals, joints)."""
        if not 0 <= frame < self.frames:
            raise IndexError(f"frame {frame} outside 0..{self.frames - 1}")
        v, j, n = self._block(frame // BODY_BLOCK)
        k = frame % BODY_BLOCK
        return BodyState(v[k], j[k], n[k])

    def bodies(self, frames) -> list:
        """BodyState for an arbitrary set of frames, evaluated in one batch (e.g. keyframes)."""
        check_stop()  # a person's batch is a unit of work: a stop signal holds through many people
        frames = np.asarray(list(frames))
        v, j, n = self._world(self.body_model.forward(**self.model_kwargs(self._params(frames))))
        return [BodyState(v[i], j[i], n[i]) for i in range(len(frames))]

    def body_joints(self, frames=None) -> np.ndarray:
        """(T, 55, 3) world joints for the given frames (default: all), without skinning the mesh."""
        frames = np.arange(self.frames) if frames is None else np.asarray(list(frames))
        joints = self.body_model.joints(**self.model_kwargs(self._params(frames)))
        return transform_points(self.human.model_to_world, joints).astype(np.float32)

    def body_between(self, time):
        """(BodyState, SurfaceState) at a time between frames (motion blur's sub-frames)."""
        params = params_at(self.human.params, [time], self.human.use_pca)
        out = self.body_model.forward(**self.model_kwargs(params))
        v, j, n = self._world(out)
        body = BodyState(v[0], j[0], n[0])
        surface = SurfaceState(body.vertices, body.normals) if self.character is None else \
            self._surface_between(params)
        return body, surface

    # -- the character and the rendered surface -----------------------------------------------
    @cached_property
    def character(self):
        """The person's rigged character (scenes/character/driver.py), or None: the SMPL-X body
        is what is rendered."""
        if self.human.character is None:
            return None
        from scenes.character.driver import CharacterDriver

        betas = self.human.params["betas"]
        world_up_in_model = exact_math.matrix_vector(exact_math.inverse_3x3(self.human.model_to_world[:3, :3]),
                                                     np.array([0.0, 0.0, 1.0]))
        return CharacterDriver(self.human.character, self.body_model.rest_joints(betas),
                               self.body_model.rest_feet(betas), world_up_in_model)

    @cached_property
    def surface_model(self):
        """What is rendered as this person (scenes/human_surface.HumanSurface)."""
        if self.character is None:
            return body_surface(self.body_model)
        return character_surface(self.character, self.body_model, self.human.params["betas"])

    def surface(self, t: int) -> SurfaceState:
        """The person as rendered at frame t (world, float32)."""
        if self.character is None:
            body = self.body(t)
            return SurfaceState(body.vertices, body.normals)
        index = t // BODY_BLOCK  # posed a block of frames at a time, as the body is
        cache = self._surface_cache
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
        normals = self.surface_model.normals(posed)
        return [SurfaceState(v, n) for v, n in zip(posed, normals)]

    def _surface_between(self, params):
        world_rot, joints = self.body_model.joint_frames(**self.model_kwargs(params))
        posed, = self.character.pose(world_rot, joints)
        vertices = transform_points(self.human.model_to_world, np.concatenate(posed.vertices)).astype(np.float32)
        return SurfaceState(vertices, self.surface_model.normals(vertices[None])[0])

    def character_joints(self, frames):
        """(T, K, 3) world positions of the character's joints at these frames (no skinning)."""
        frames = np.asarray(list(frames))
        world_rot, joints = self.body_model.joint_frames(**self.model_kwargs(self._params(frames)))
        _, rig = self.character.retarget.pose(world_rot, joints)
        return transform_points(self.human.model_to_world, rig).astype(np.float32)

    def posed_character(self, frames):
        """[(list of mesh vertices (V, 3), rig joints (K, 3))] in the world frame, float32, at
        these frames: the character the motion drives (labels stay the SMPL-X body's)."""
        frames = np.asarray(list(frames))
        world_rot, joints = self.body_model.joint_frames(**self.model_kwargs(self._params(frames)))
        m = self.human.model_to_world
        return [([transform_points(m, v).astype(np.float32) for v in posed.vertices],
                 transform_points(m, posed.joints).astype(np.float32))
                for posed in self.character.pose(world_rot, joints)]


def followed_person(people, follow, instances, part_transforms_at, frames):
    """The person B.7's camera follows: `camera.follow`'s, else the one whose wrist comes
    nearest a dynamic object's surface (exact closest points, 16 sampled frames; an object's
    origin would favour a hand near the middle of a big cabinet over one touching its door),
    else the first; None without people."""
    from scenes.engines.geometry_queries import MeshQuery

    if not people:
        return None
    if follow is not None:
        return next(p for p in people if p.name == follow)
    dynamic = [inst for inst in instances if inst.dynamic and inst.class_name != "light"]
    if len(people) == 1 or not dynamic:
        return people[0]
    sample = np.unique(np.linspace(0, frames - 1, min(frames, 16)).astype(int))
    wrists = [JOINT_INDEX[j] for j in HAND_JOINTS]
    hands = [person.body_joints(sample)[:, wrists].astype(np.float64) for person in people]  # each (S, 2, 3)
    nearest = np.full(len(people), np.inf)
    for inst in dynamic:
        for p, part in enumerate(inst.parts):
            if not len(part.faces):
                continue
            query = MeshQuery(part.vertices, part.faces)  # in the part's frame: the hands are moved there
            for k, t in enumerate(sample):
                world_from_part = part_transforms_at(inst, t)[p]
                points = np.concatenate([transform_points(exact_math.inverse_affine(world_from_part), h[k])
                                         for h in hands])
                _, distance, _, _ = query.query(points, 1e3)
                # distances in the part's frame: scaled back by the transform's (uniform) scale
                scale = np.cbrt(abs(np.linalg.det(world_from_part[:3, :3])))
                nearest = np.minimum(nearest, (distance * scale).reshape(len(people), -1).min(1))
    return people[int(np.argmin(nearest))]
