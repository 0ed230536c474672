"""A stand-in SMPL-X model file, generated deterministically in the official npz format.

The real SMPL-X files are licensed and cannot ship with hsi-render. The stand-in has the same
keys and array shapes (10,475 vertices, 55 joints, 400 shape/expression components, 486 pose
correctives, 45-d hand PCA), the official kinematic tree and a plausible rest skeleton (metres,
y-up, facing +z, like SMPL-X). Its surface is one rounded tube per joint segment, skinned to that
joint and blended with its parent near the joint, UV-mapped with xatlas.
"""
from pathlib import Path

import numpy as np

from scenes.body.smplx_layout import JOINT_INDEX, NUM_JOINTS, PARENTS
from scenes.io_utils import atomic_path

NUM_VERTICES = 10475
NUM_SHAPE, NUM_EXPRESSION = 300, 100
AROUND = 12  # vertices per ring of most tubes

# Rest joints (x = body's left, y up, z forward), close to SMPL-X neutral's.
_LEFT_REST = {
    "hip": (0.06, -0.44, -0.01), "knee": (0.11, -0.82, 0.0), "ankle": (0.09, -1.22, -0.04),
    "foot": (0.12, -1.28, 0.08), "collar": (0.07, 0.10, 0.0), "shoulder": (0.17, 0.12, -0.01),
    "elbow": (0.43, 0.10, -0.03), "wrist": (0.68, 0.11, -0.02), "eye_smplhf": (0.03, 0.33, 0.10),
    "index1": (0.78, 0.11, 0.03), "index2": (0.81, 0.11, 0.032), "index3": (0.835, 0.11, 0.033),
    "middle1": (0.785, 0.11, 0.005), "middle2": (0.82, 0.11, 0.005), "middle3": (0.848, 0.11, 0.005),
    "ring1": (0.78, 0.108, -0.018), "ring2": (0.812, 0.108, -0.019), "ring3": (0.838, 0.108, -0.02),
    "pinky1": (0.77, 0.104, -0.038), "pinky2": (0.795, 0.104, -0.04), "pinky3": (0.815, 0.104, -0.041),
    "thumb1": (0.705, 0.095, 0.035), "thumb2": (0.73, 0.088, 0.06), "thumb3": (0.752, 0.083, 0.077),
}
_CENTRE_REST = {
    "pelvis": (0.0, -0.35, 0.01), "spine1": (0.0, -0.24, -0.02), "spine2": (0.0, -0.10, 0.0),
    "spine3": (0.0, -0.04, 0.02), "neck": (0.0, 0.18, -0.01), "head": (0.0, 0.27, 0.04),
    "jaw": (0.0, 0.25, 0.06),
}

# Tube radii per joint segment: (across, depth) in metres.
_RADII = {
    "pelvis": (0.15, 0.10), "spine1": (0.14, 0.10), "spine2": (0.15, 0.10), "spine3": (0.16, 0.10),
    "neck": (0.05, 0.05), "head": (0.085, 0.10), "jaw": (0.045, 0.03), "eye_smplhf": (0.012, 0.012),
    "collar": (0.045, 0.045), "shoulder": (0.05, 0.05), "elbow": (0.04, 0.04), "wrist": (0.045, 0.015),
    "hip": (0.075, 0.075), "knee": (0.055, 0.055), "ankle": (0.035, 0.045), "foot": (0.035, 0.03),
    "thumb": (0.01, 0.01), "finger": (0.008, 0.008),
}


def rest_joints() -> np.ndarray:
    joints = np.zeros((NUM_JOINTS, 3))
    for name, index in JOINT_INDEX.items():
        if name.startswith(("left_", "right_")):
            side, part = name.split("_", 1)
            x, y, z = _LEFT_REST[part]
            joints[index] = (x if side == "left" else -x, y, z)
        else:
            joints[index] = _CENTRE_REST[name]
    return joints


def _segment_end(joints, j):
    """Where joint j's tube ends: its main child, or an extension for leaves."""
    name = [n for n, i in JOINT_INDEX.items() if i == j][0]
    main_child = {"pelvis": "spine1", "spine3": "neck", "left_wrist": "left_middle1",
                  "right_wrist": "right_middle1", "head": None, "jaw": None}
    if name in main_child and main_child[name]:
        return joints[JOINT_INDEX[main_child[name]]]
    children = [c for c in range(NUM_JOINTS) if PARENTS[c] == j]
    if name not in main_child and len(children) == 1:
        return joints[children[0]]
    extensions = {"head": (0, 0.14, 0.0), "jaw": (0, -0.04, 0.05)}
    if name in extensions:
        return joints[j] + np.array(extensions[name])
    if name.endswith("eye_smplhf"):
        return joints[j] + np.array([0, 0, 0.005])
    if name.endswith("_foot"):
        return joints[j] + np.array([0, 0.0, 0.06])
    direction = joints[j] - joints[PARENTS[j]]
    return joints[j] + 0.8 * direction  # fingertips


def _radii(name):
    part = name.split("_", 1)[1] if name.startswith(("left_", "right_")) else name
    if part.startswith("thumb"):
        return _RADII["thumb"]
    if part[:-1] in ("index", "middle", "ring", "pinky"):
        return _RADII["finger"]
    return _RADII[part]


def _tube(a, b, radii, rings, around, cap_rings=3):
    """Rounded tube from a to b: vertices (N, 3), faces, axial parameter s per vertex (0 at a),
    and the indices of the ring centred exactly on a (for the joint regressor)."""
    axis = b - a
    length = np.linalg.norm(axis)
    d = axis / length if length > 1e-9 else np.array([0.0, 0.0, 1.0])
    helper = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(helper, d)
    u /= np.linalg.norm(u)
    w = np.cross(d, u)
    if abs(d[1]) > 0.7:  # vertical segments: across = x, depth = z, as for the torso
        u, w = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
        u = u - d * (u @ d); u /= np.linalg.norm(u)
        w = np.cross(d, u)
    ru, rw = radii
    r_axial = min(ru, rw)
    # Ring axial offsets and radial scales: cap at a, cylinder, cap at b.
    cap = np.linspace(0, np.pi / 2, cap_rings + 2)[1:-1]  # the pole closes the cap: no zero-radius ring
    offsets, scales = [], []
    for angle in cap[::-1]:
        offsets.append(-r_axial * np.sin(angle)); scales.append(np.cos(angle))
    start_ring = len(offsets)
    for s in np.linspace(0, 1, rings):
        offsets.append(s * length); scales.append(1.0)
    for angle in cap:
        offsets.append(length + r_axial * np.sin(angle)); scales.append(np.cos(angle))
    offsets, scales = np.array(offsets), np.array(scales)
    theta = np.linspace(0, 2 * np.pi, around, endpoint=False)
    ring_dirs = np.cos(theta)[:, None] * u * ru + np.sin(theta)[:, None] * w * rw
    verts = a + offsets[:, None, None] * d + scales[:, None, None] * ring_dirs[None]
    verts = verts.reshape(-1, 3)
    pole_a = a - r_axial * d
    pole_b = a + (length + r_axial) * d
    verts = np.vstack([verts, pole_a, pole_b])
    n_rings = len(offsets)
    faces = []
    for r in range(n_rings - 1):
        for k in range(around):
            i0, i1 = r * around + k, r * around + (k + 1) % around
            j0, j1 = i0 + around, i1 + around
            faces += [(i0, i1, j1), (i0, j1, j0)]
    pa, pb = n_rings * around, n_rings * around + 1
    last = (n_rings - 1) * around
    for k in range(around):
        faces.append((pa, (k + 1) % around, k))
        faces.append((pb, last + k, last + (k + 1) % around))
    s = np.concatenate([np.repeat(offsets / max(length, 1e-9), around), [-1.0, 2.0]])
    centre_ring = np.arange(start_ring * around, (start_ring + 1) * around)
    return verts, np.array(faces), s, centre_ring


def _tube_vertex_count(rings, around, cap_rings=3):
    return (rings + 2 * cap_rings) * around + 2


def _plan_rings(joints):
    """Rings per segment, with the torso's ring count and width tuned so the total is exact."""
    plan = {}
    for j in range(NUM_JOINTS):
        length = np.linalg.norm(_segment_end(joints, j) - joints[j])
        plan[j] = [max(2, int(round(length / 0.012)) + 2), AROUND]
    torso = JOINT_INDEX["spine2"]
    others = sum(_tube_vertex_count(*plan[j]) for j in plan if j != torso)
    remaining = NUM_VERTICES - others
    for around in range(40, 8, -1):
        rings = (remaining - 2) / around - 6
        if rings == int(rings) and rings >= 2:
            plan[torso] = [int(rings), around]
            return plan
    raise RuntimeError("no exact ring plan for the stand-in body")


def build_standin(seed: int = 0) -> dict:
    """The stand-in model's arrays, keyed exactly as the official SMPLX_*.npz."""
    import xatlas

    rng = np.random.default_rng(seed)
    joints = rest_joints()
    plan = _plan_rings(joints)
    names = {i: n for n, i in JOINT_INDEX.items()}
    verts, faces, weights, regressor = [], [], [], np.zeros((NUM_JOINTS, NUM_VERTICES))
    radial = []
    offset = 0
    for j in range(NUM_JOINTS):
        rings, around = plan[j]
        end = _segment_end(joints, j)
        v, f, s, centre = _tube(joints[j], end, _radii(names[j]), rings, around)
        w = np.zeros((len(v), NUM_JOINTS))
        if PARENTS[j] >= 0:
            own = np.clip(0.5 + s / 0.3, 0.5, 1.0)  # blend with the parent within 15 % of the joint
            w[:, j], w[:, PARENTS[j]] = own, 1.0 - own
        else:
            w[:, j] = 1.0
        regressor[j, offset + centre] = 1.0 / len(centre)
        axis_points = joints[j] + np.clip(s, 0, 1)[:, None] * (end - joints[j])
        radial.append(v - axis_points)
        verts.append(v); faces.append(f + offset); weights.append(w)
        offset += len(v)
    v_template = np.vstack(verts)
    assert len(v_template) == NUM_VERTICES
    faces = np.vstack(faces).astype(np.uint32)
    weights = np.vstack(weights)
    radial = np.vstack(radial)

    floor_y = v_template[:, 1].min()
    shapedirs = np.zeros((NUM_VERTICES, 3, NUM_SHAPE + NUM_EXPRESSION))
    shapedirs[:, :, 0] = (v_template - [0, floor_y, 0]) * 0.03  # +1 beta ≈ 3 % taller
    shapedirs[:, :, 1] = radial * 0.08                            # girth
    freq = rng.normal(size=(NUM_SHAPE - 2, 3)) * 3.0
    phase = rng.uniform(0, 2 * np.pi, size=NUM_SHAPE - 2)
    for k in range(NUM_SHAPE - 2):
        shapedirs[:, :, k + 2] = 0.002 / (1 + k / 10) * np.sin(v_template @ freq[k] + phase[k])[:, None] * radial / (
            np.linalg.norm(radial, axis=1, keepdims=True) + 1e-9)
    head = weights[:, [JOINT_INDEX["head"], JOINT_INDEX["jaw"]]].sum(1)[:, None]
    for k in range(NUM_EXPRESSION):
        field = np.sin(v_template @ rng.normal(size=3) * 20 + rng.uniform(0, 6.3))
        shapedirs[:, :, NUM_SHAPE + k] = 0.001 / (1 + k / 10) * head * field[:, None] * radial
    # Pose correctives: small smooth displacements of the vertices each joint's rotation moves.
    posedirs = np.zeros((NUM_VERTICES, 3, (NUM_JOINTS - 1) * 9))
    for j in range(1, NUM_JOINTS):
        mask = weights[:, j][:, None] * (1 - weights[:, j][:, None]) * 4  # only where it blends
        posedirs[:, :, (j - 1) * 9:(j) * 9] = mask[:, :, None] * radial[:, :, None] * 0.02 * rng.normal(size=(1, 1, 9))
    components = {}
    for side in ("l", "r"):
        q, _ = np.linalg.qr(rng.normal(size=(45, 45)))
        components[f"hands_components{side}"] = q
        mean = np.zeros((15, 3))
        mean[:, 2] = 0.15 if side == "l" else -0.15  # a relaxed curl about each finger's z
        components[f"hands_mean{side}"] = mean.reshape(45)
    _, indices, uvs = xatlas.parametrize(v_template.astype(np.float32), faces)
    kintree = np.stack([PARENTS, np.arange(NUM_JOINTS)]).astype(np.int64)
    kintree[0, 0] = 4294967295  # the official files store the root's parent as uint32 -1
    return {
        "v_template": v_template.astype(np.float64), "f": faces,
        "shapedirs": shapedirs.astype(np.float64), "posedirs": posedirs.astype(np.float64),
        "J_regressor": regressor, "weights": weights, "kintree_table": kintree,
        "vt": uvs.astype(np.float64), "ft": indices.astype(np.uint32), **components,
    }


def write_standin(path, seed: int = 0) -> Path:
    """Write the stand-in model (npz) atomically; returns the path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **build_standin(seed))
    return path
