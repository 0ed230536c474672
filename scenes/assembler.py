"""What is where at frame t: the per-frame world state every stage reads.

Static geometry is held once, in object space, with its transform; only transforms and the
people's vertices change per frame. Each person (scenes/people.py) is evaluated in blocks of
frames and cached.
"""
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from scenes.body.body_model import BodyModel
from scenes.conventions import transform_points
from scenes.engines.mitsuba_runtime import DEFAULT_VARIANT
from scenes.sequence.manifest import Instance, Sequence

from .engines.ray_scenes import RayScenes
from .human_surface import SurfaceState, crowd_state, crowd_surface
from .people import BODY_BLOCK, BodyState, Person, followed_person  # noqa: F401  (BodyState, BODY_BLOCK re-exported)


@dataclass
class FrameState:
    frame: int
    part_transforms: dict      # instance id -> (P, 4, 4) world-from-part
    bodies: list               # each person's SMPL-X body (BodyState), in person order: what the labels are of
    surface: SurfaceState | None = None  # the people as rendered (their bodies or characters), one crowd surface

    @property
    def body(self):
        """The only person's body (None without people); several people: use `bodies`."""
        if len(self.bodies) > 1:
            raise ValueError("this frame holds several people: use FrameState.bodies")
        return self.bodies[0] if self.bodies else None


class SceneAssembler:
    """The per-frame scene state every stage reads: instance part transforms, the posed people
    (scenes/people.py: bodies, characters) and their crowd surface as rendered, built from a
    Sequence (each body model file loaded once)."""
    def __init__(self, sequence: Sequence, body_model: BodyModel | None = None, body_models: dict | None = None):
        """body_model / body_models ({path: BodyModel}): models loaded already, used for the
        people whose model file they are."""
        self.sequence = sequence
        self.body_models = dict(body_models or {})
        if body_model is not None:
            self.body_models[str(body_model.path)] = body_model
        self._ray_scenes = {}  # variant -> RayScenes
        self._crowd_cache = {}

    @property
    def instances(self) -> list[Instance]:
        return self.sequence.instances

    @property
    def frames(self):
        return self.sequence.frames

    def _load_model(self, path):
        key = str(path)
        if key not in self.body_models:
            self.body_models[key] = BodyModel.load(path)
        return self.body_models[key]

    @cached_property
    def people(self) -> list[Person]:
        """Every person of the sequence, in the manifest's order."""
        return [Person(human, self.frames, self._load_model) for human in self.sequence.humans]

    def person(self, name_or_id) -> Person:
        """The person of this name or instance id (KeyError when there is none)."""
        for person in self.people:
            if person.name == name_or_id or person.id == name_or_id:
                return person
        raise KeyError(name_or_id)

    @cached_property
    def followed(self) -> Person | None:
        """The person B.7's camera follows (scenes/people.followed_person), or None."""
        camera = self.sequence.manifest.camera
        return followed_person(self.people, camera.follow if camera is not None else None, self.instances,
                               lambda inst, t: inst.part_transforms(t), self.frames)

    # -- one-person conveniences: the only person's (several people: ask each Person) --------
    def _only_person(self):
        if len(self.people) > 1:
            raise ValueError("this sequence holds several people: use SceneAssembler.people")
        return self.people[0] if self.people else None

    @property
    def body_model(self) -> BodyModel | None:
        person = self._only_person()
        return None if person is None else person.body_model

    @property
    def character(self):
        person = self._only_person()
        return None if person is None else person.character

    def body(self, t):
        """The only person's posed SMPL-X body at frame t (None without people)."""
        person = self._only_person()
        return None if person is None else person.body(t)

    def bodies(self, frames):
        """The only person's bodies at these frames (Person.bodies)."""
        return self._only_person().bodies(frames)

    def body_joints(self, frames=None):
        """The only person's (T, 55, 3) world joints (Person.body_joints)."""
        return self._only_person().body_joints(frames)

    def posed_character(self, frames):
        """The only person's posed character (Person.posed_character)."""
        return self._only_person().posed_character(frames)

    def character_joints(self, frames):
        """The only person's character joints (Person.character_joints)."""
        return self._only_person().character_joints(frames)

    def forget_bodies(self):
        """Drop the cached body (and character) blocks; the next access evaluates them again."""
        for person in self.people:
            person.forget()
        self._crowd_cache.clear()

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

    # -- the people as rendered: one crowd surface -------------------------------------------
    @cached_property
    def human_surface(self):
        """What is rendered as the people (scenes/human_surface.py: one surface, person by
        person), or None without people."""
        if not self.people:
            return None
        return crowd_surface([p.surface_model for p in self.people])

    def surface(self, t: int) -> SurfaceState | None:
        """The people as rendered at frame t (world, float32), or None without people."""
        if not self.people:
            return None
        if len(self.people) == 1:
            return self.people[0].surface(t)
        if t not in self._crowd_cache:
            if len(self._crowd_cache) >= 3:  # t-1, t, t+1 for the motion passes
                self._crowd_cache.pop(next(iter(self._crowd_cache)))
            self._crowd_cache[t] = crowd_state([p.surface(t) for p in self.people])
        return self._crowd_cache[t]

    def surfaces(self, frames) -> list:
        """The crowd's SurfaceState for a set of frames, evaluated in one batch per person."""
        frames = list(frames)
        per_person = [p.surfaces(frames) for p in self.people]
        return [crowd_state([states[i] for states in per_person]) for i in range(len(frames))]

    def label_index(self):
        """(V,) per crowd-surface vertex: its index into the people's SMPL-X-vertex labels
        concatenated in person order (contact: what reaches the pixels)."""
        return self.human_surface.label_index([p.body_model.num_vertices for p in self.people])

    def frame(self, t: int) -> FrameState:
        """Frame t's scene state: every instance's part transforms, the bodies, the surface."""
        if not 0 <= t < self.frames:
            raise IndexError(f"frame {t} outside 0..{self.frames - 1}")
        transforms = {inst.id: inst.part_transforms(t) for inst in self.instances}
        return FrameState(t, transforms, [p.body(t) for p in self.people], self.surface(t))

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
        between = [p.body_between(time) for p in self.people]
        surface = crowd_state([s for _, s in between]) if between else None
        return FrameState(t0, transforms, [b for b, _ in between], surface)

    def world_parts(self, t: int):
        """Yield (instance, part, world vertices (V, 3)) at frame t — for exporters and tests."""
        for inst in self.instances:
            mats = inst.part_transforms(t)
            for part, m in zip(inst.parts, mats):
                yield inst, part, transform_points(m, part.vertices)
