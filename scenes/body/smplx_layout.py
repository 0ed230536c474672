"""SMPL-X's fixed layout: 55 joints, their parents, and the body parts later stages label."""
import numpy as np

JOINT_NAMES = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "jaw", "left_eye_smplhf", "right_eye_smplhf",
    "left_index1", "left_index2", "left_index3", "left_middle1", "left_middle2", "left_middle3",
    "left_pinky1", "left_pinky2", "left_pinky3", "left_ring1", "left_ring2", "left_ring3",
    "left_thumb1", "left_thumb2", "left_thumb3",
    "right_index1", "right_index2", "right_index3", "right_middle1", "right_middle2",
    "right_middle3", "right_pinky1", "right_pinky2", "right_pinky3", "right_ring1", "right_ring2",
    "right_ring3", "right_thumb1", "right_thumb2", "right_thumb3",
)
PARENTS = np.array(
    [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 15, 15, 15,
     20, 25, 26, 20, 28, 29, 20, 31, 32, 20, 34, 35, 20, 37, 38,
     21, 40, 41, 21, 43, 44, 21, 46, 47, 21, 49, 50, 21, 52, 53],
    dtype=np.int64,
)
NUM_JOINTS = 55
NUM_BODY_JOINTS = 21  # body_pose covers joints 1..21
JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}

LEFT_HAND_JOINTS = tuple(range(25, 40))
RIGHT_HAND_JOINTS = tuple(range(40, 55))
# The hand joints the camera's visibility test uses: the wrist and all finger joints.
HAND_JOINT_SETS = {
    "left": (JOINT_INDEX["left_wrist"],) + LEFT_HAND_JOINTS,
    "right": (JOINT_INDEX["right_wrist"],) + RIGHT_HAND_JOINTS,
}

# Body parts, 1-based in the `part` pass (0 = not the body). Each joint's skinned vertices belong
# to the part that joint moves.
PART_NAMES = (
    "head", "torso", "left_upper_arm", "left_forearm", "left_hand", "right_upper_arm",
    "right_forearm", "right_hand", "left_thigh", "left_calf", "left_foot", "right_thigh",
    "right_calf", "right_foot",
)
_JOINT_PART = {
    "pelvis": "torso", "spine1": "torso", "spine2": "torso", "spine3": "torso",
    "left_collar": "torso", "right_collar": "torso", "neck": "head", "head": "head",
    "jaw": "head", "left_eye_smplhf": "head", "right_eye_smplhf": "head",
    "left_shoulder": "left_upper_arm", "left_elbow": "left_forearm", "left_wrist": "left_hand",
    "right_shoulder": "right_upper_arm", "right_elbow": "right_forearm", "right_wrist": "right_hand",
    "left_hip": "left_thigh", "left_knee": "left_calf", "left_ankle": "left_foot",
    "left_foot": "left_foot", "right_hip": "right_thigh", "right_knee": "right_calf",
    "right_ankle": "right_foot", "right_foot": "right_foot",
}


def joint_part(joint_index: int) -> int:
    """1-based part id of a joint (finger joints belong to their hand)."""
    name = JOINT_NAMES[joint_index]
    if name.startswith("left_") and joint_index in LEFT_HAND_JOINTS:
        return PART_NAMES.index("left_hand") + 1
    if name.startswith("right_") and joint_index in RIGHT_HAND_JOINTS:
        return PART_NAMES.index("right_hand") + 1
    return PART_NAMES.index(_JOINT_PART[name]) + 1


JOINT_TO_PART = np.array([joint_part(j) for j in range(NUM_JOINTS)], dtype=np.int32)
