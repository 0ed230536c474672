"""Which bone of a rig is which SMPL-X joint: detected from the joint names (Mixamo with any
`mixamorig*:` prefix or none, as Ready Player Me names them; Character Creator 3/4 `CC_Base_`;
Unreal's mannequin), from the VRM humanoid extension's `humanBones` (0.x and 1.0), or given as a
`bones:` map that overrides. Helper bones (CC's twist and share bones, Unreal's twist bones) map
to no joint: they follow their parent (retarget.py)."""
import logging
import re

from scenes.body.smplx_layout import JOINT_NAMES
from scenes.errors import InputError

log = logging.getLogger(__name__)

# a rig must have these to be driven (the limbs' chains and the head)
REQUIRED = ("pelvis", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
            "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "head")
_FINGERS = ("index", "middle", "pinky", "ring", "thumb")


def _sided(table):
    """{smplx joint: bone} for both sides from templates with {S} (Left/Right), {s} (L/R), {lr}
    (l/r) or {side} (left/right)."""
    out = {}
    for joint, bone in table.items():
        if "{side}" not in joint:
            out[joint] = bone
            continue
        for side, word, letter in (("left", "Left", "L"), ("right", "Right", "R")):
            out[joint.format(side=side)] = bone.format(S=word, s=letter, lr=letter.lower(), side=side)
    return out


MIXAMO = _sided({
    "pelvis": "Hips", "{side}_hip": "{S}UpLeg", "{side}_knee": "{S}Leg", "{side}_ankle": "{S}Foot",
    "{side}_foot": "{S}ToeBase", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck",
    "head": "Head", "{side}_collar": "{S}Shoulder", "{side}_shoulder": "{S}Arm", "{side}_elbow": "{S}ForeArm",
    "{side}_wrist": "{S}Hand",
    **{f"{{side}}_{finger}{k}": f"{{S}}Hand{finger.capitalize()}{k}" for finger in _FINGERS for k in (1, 2, 3)},
})
CHARACTER_CREATOR = _sided({
    "pelvis": "CC_Base_Hip", "{side}_hip": "CC_Base_{s}_Thigh", "{side}_knee": "CC_Base_{s}_Calf",
    "{side}_ankle": "CC_Base_{s}_Foot", "{side}_foot": "CC_Base_{s}_ToeBase", "spine1": "CC_Base_Waist",
    "spine2": "CC_Base_Spine01", "spine3": "CC_Base_Spine02", "neck": "CC_Base_NeckTwist01", "head": "CC_Base_Head",
    "jaw": "CC_Base_JawRoot", "{side}_eye_smplhf": "CC_Base_{s}_Eye", "{side}_collar": "CC_Base_{s}_Clavicle",
    "{side}_shoulder": "CC_Base_{s}_Upperarm", "{side}_elbow": "CC_Base_{s}_Forearm",
    "{side}_wrist": "CC_Base_{s}_Hand",
    **{f"{{side}}_{finger}{k}": f"CC_Base_{{s}}_{'Mid' if finger == 'middle' else finger.capitalize()}{k}"
       for finger in _FINGERS for k in (1, 2, 3)},
})
UNREAL = _sided({
    "pelvis": "pelvis", "{side}_hip": "thigh_{lr}", "{side}_knee": "calf_{lr}", "{side}_ankle": "foot_{lr}",
    "{side}_foot": "ball_{lr}", "spine1": "spine_01", "spine2": "spine_02", "spine3": "spine_03", "neck": "neck_01",
    "head": "head", "{side}_collar": "clavicle_{lr}", "{side}_shoulder": "upperarm_{lr}",
    "{side}_elbow": "lowerarm_{lr}", "{side}_wrist": "hand_{lr}",
    **{f"{{side}}_{finger}{k}": f"{finger}_0{k}_{{lr}}" for finger in _FINGERS for k in (1, 2, 3)},
})
# VRM humanBones: 1.0 names the thumb Metacarpal/Proximal/Distal, 0.x Proximal/Intermediate/Distal
_VRM_SEGMENTS = ("Proximal", "Intermediate", "Distal")
VRM = _sided({
    "pelvis": "hips", "{side}_hip": "{side}UpperLeg", "{side}_knee": "{side}LowerLeg", "{side}_ankle": "{side}Foot",
    "{side}_foot": "{side}Toes", "spine1": "spine", "spine2": "chest", "spine3": "upperChest", "neck": "neck",
    "head": "head", "jaw": "jaw", "{side}_eye_smplhf": "{side}Eye", "{side}_collar": "{side}Shoulder",
    "{side}_shoulder": "{side}UpperArm", "{side}_elbow": "{side}LowerArm", "{side}_wrist": "{side}Hand",
    **{f"{{side}}_{finger}{k}": f"{{side}}{'Little' if finger == 'pinky' else finger.capitalize()}{_VRM_SEGMENTS[k - 1]}"
       for finger in _FINGERS for k in (1, 2, 3)},
})
VRM_1_THUMB = {f"{side}_thumb{k}": f"{side}Thumb{segment}" for side in ("left", "right")
               for k, segment in zip((1, 2, 3), ("Metacarpal", "Proximal", "Distal"))}

CONVENTIONS = {"mixamo": MIXAMO, "character_creator": CHARACTER_CREATOR, "unreal": UNREAL}
_MIXAMO_PREFIX = re.compile(r"^mixamorig[0-9]*[:_]")


def _strip(name):
    return _MIXAMO_PREFIX.sub("", name)


def detect_bone_map(skin, explicit=None):
    """{SMPL-X joint index: skin joint index} and the convention's name ("vrm", "mixamo",
    "character_creator", "unreal" or "bones"); InputError naming the file and the first required
    bone it lacks. `explicit` ({SMPL-X joint name: bone name}) overrides what is detected."""
    names = list(skin.joint_names)
    index = {name: i for i, name in enumerate(names)}
    stripped = {_strip(name): i for i, name in enumerate(names)}
    found, convention = {}, None
    if skin.vrm_bones:
        table = {**VRM, **(VRM_1_THUMB if "leftThumbMetacarpal" in skin.vrm_bones or
                           "rightThumbMetacarpal" in skin.vrm_bones else {})}
        found = {joint: skin.vrm_bones[bone] for joint, bone in table.items() if bone in skin.vrm_bones}
        convention = "vrm"
    else:
        scores = {conv: sum(bone in (stripped if conv == "mixamo" else index) for bone in table.values())
                  for conv, table in CONVENTIONS.items()}
        convention = max(scores, key=scores.get)
        if scores[convention] == 0 and not explicit:
            raise InputError("is not a humanoid rig hsi-render knows (no Mixamo, Character Creator, Unreal or VRM "
                             "bone names); give a `bones:` map (SMPL-X joint -> bone name)", file=skin.file,
                             field="bones")
        lookup = stripped if convention == "mixamo" else index
        found = {joint: lookup[bone] for joint, bone in CONVENTIONS[convention].items() if bone in lookup}
    for joint, bone in (explicit or {}).items():
        if joint not in JOINT_NAMES:
            raise InputError(f"'{joint}' is no SMPL-X joint (e.g. {', '.join(JOINT_NAMES[:4])}, ...)",
                             file=skin.file, field=f"bones.{joint}")
        if bone not in index:
            raise InputError(f"names bone '{bone}', which the rig does not have", file=skin.file, field=f"bones.{joint}")
        found[joint] = index[bone]
        convention = "bones" if convention is None else convention
    for joint in REQUIRED:
        if joint not in found:
            wanted = CONVENTIONS.get(convention, VRM).get(joint, joint)
            raise InputError(f"rig ({convention}) lacks the bone for SMPL-X '{joint}' ('{wanted}'); add it to "
                             f"`bones:`", file=skin.file, field="bones")
    unmapped = [j for j in JOINT_NAMES if j not in found]
    if unmapped:
        log.warning("%s: %d of SMPL-X's %d joints have no bone in this rig (%s...): they do not move it",
                    skin.file, len(unmapped), len(JOINT_NAMES), ", ".join(unmapped[:4]))
    return {JOINT_NAMES.index(joint): bone for joint, bone in found.items()}, convention
