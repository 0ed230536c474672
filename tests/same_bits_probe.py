"""Run in a subprocess by tests/test_same_bits.py: the world state and every ground-truth channel
of the sequences named on the command line, as one JSON line of SHA-256 digests."""
import hashlib
import json
import sys
from pathlib import Path

import numpy as np


def _digest(array):
    return hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()


def world_and_truth(manifest, out_dir):
    from render import RenderSettings, render_sequence
    from render import read_exr
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    sequence = load_sequence(manifest)
    assembler = SceneAssembler(sequence)
    digests = {}
    if sequence.human is not None:
        bodies = [assembler.body(t) for t in range(sequence.frames)]
        for key in ("vertices", "joints", "normals"):
            digests[key] = _digest(np.stack([getattr(b, key) for b in bodies]))
        digests["joints_only"] = _digest(assembler.body_joints())
    digests["object_poses"] = _digest(np.concatenate(
        [np.stack([inst.part_transforms(t) for t in range(sequence.frames)]).ravel() for inst in sequence.instances]))
    passes = ("depth", "normal", "instance", "semantic", "contact", "part", "distance", "alpha")
    render_sequence(manifest, out_dir, RenderSettings(width=64, height=48, passes=passes, progress=False,
                                                      video=False, denoise="none"))
    digests["camera.json"] = _digest(json.dumps(json.loads((Path(out_dir) / "camera.json").read_text())["frames"]).encode())
    for exr in sorted(Path(out_dir).glob("exr/*.exr")):
        for channel, values in sorted(read_exr(exr).items()):
            digests[f"{exr.stem}/{channel}"] = _digest(values)
    for name in ("contact.npz", "keypoints.npz", "smplx_world.npz", "smplx_camera.npz"):
        path = Path(out_dir) / "annotations" / name
        if path.is_file():
            with np.load(path) as data:
                for key in sorted(data.files):
                    digests[f"{name}/{key}"] = _digest(data[key])
    return digests


def character():
    """The Character Creator rig of TRUMANS' test.glb driven by the real TRUMANS segment: its
    skinning matrices and skinned vertices (scenes/character/)."""
    from scenes.body.body_model import BodyModel
    from scenes.body.standin_model import write_standin
    from scenes.character.bone_maps import detect_bone_map
    from scenes.character.gltf_skin import load_skin
    from scenes.character.retarget import Retarget
    from scenes.sequence.motion import load_motion
    from tests.conftest import FIXTURES

    if not (FIXTURES / "trumans" / "test.glb").is_file():
        return {}  # a clone without the fixtures: the demo's digests are compared alone
    model = BodyModel.load(write_standin(Path(sys.argv[1]) / "standin" / "SMPLX_NEUTRAL.npz"))
    m = load_motion(FIXTURES / "trumans" / "2023-02-12@22-16-01_smplx_results.pkl", frames=20)
    world_rot, joints = model.joint_frames(m["global_orient"], m["body_pose"], m["left_hand_pose"],
                                           m["right_hand_pose"], m["transl"], m["betas"])
    skin = load_skin(FIXTURES / "trumans" / "test.glb")
    retarget = Retarget(skin, detect_bone_map(skin)[0], model.rest_joints(m["betas"]),
                        body_feet=model.rest_feet(m["betas"]))
    matrices, _ = retarget.pose(world_rot, joints)
    # the unfolded bind vertices (an L-BFGS of its own: unfold.py) and the mesh skinned from them
    return {"matrices": _digest(matrices), "unfolded": _digest(retarget.vertices[0]),
            "vertices": _digest(retarget.skinned(matrices)[0])}


if __name__ == "__main__":
    out_root = Path(sys.argv[1])
    result = {Path(m).parent.name: world_and_truth(m, out_root / Path(m).parent.name) for m in sys.argv[2:]}
    result["character"] = character()
    print(json.dumps(result))
