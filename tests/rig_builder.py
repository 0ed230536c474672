"""Small synthetic humanoid rigs as GLB files, built with pygltflib from the SMPL-X stand-in's
rest skeleton: one node per SMPL-X joint named by a convention's table, and one skinned triangle
per joint weighted wholly to it. For the bone-map and bad-input tests."""
import numpy as np
import pygltflib

from scenes.body.smplx_layout import PARENTS


def write_rig(path, rest_joints, names, weights=True, skins=1, extensions=None):
    """names: {SMPL-X joint index: bone name} (joints left out are not in the rig)."""
    joints = sorted(names)
    node_of = {j: i for i, j in enumerate(joints)}
    nodes = []
    for j in joints:
        parent = PARENTS[j]
        while parent >= 0 and parent not in names:
            parent = PARENTS[parent]
        local = rest_joints[j] - (rest_joints[parent] if parent >= 0 else 0)
        nodes.append(pygltflib.Node(name=names[j], translation=[float(v) for v in local], children=[]))
    roots = []
    for j in joints:
        parent = PARENTS[j]
        while parent >= 0 and parent not in names:
            parent = PARENTS[parent]
        (nodes[node_of[parent]].children.append(node_of[j]) if parent >= 0 else roots.append(node_of[j]))
    tri = np.array([[0, 0, 0], [0.02, 0, 0], [0, 0.02, 0]], np.float32)
    positions = np.concatenate([rest_joints[j] + tri for j in joints]).astype(np.float32)
    indices = np.arange(len(positions), dtype=np.uint32)
    joint_ids = np.zeros((len(positions), 4), np.uint16)
    joint_ids[:, 0] = np.repeat(np.arange(len(joints)), 3)
    weight_rows = np.zeros((len(positions), 4), np.float32)
    weight_rows[:, 0] = 1.0
    ibm = np.tile(np.eye(4, dtype=np.float32), (len(joints), 1, 1))
    for i, j in enumerate(joints):
        ibm[i, :3, 3] = -rest_joints[j]
    ibm_bytes = ibm.transpose(0, 2, 1).tobytes()  # column-major
    chunks = [positions.tobytes(), indices.tobytes(), joint_ids.tobytes(), weight_rows.tobytes(), ibm_bytes]
    offsets = np.cumsum([0] + [len(c) for c in chunks])
    views = [pygltflib.BufferView(buffer=0, byteOffset=int(o), byteLength=len(c)) for o, c in zip(offsets, chunks)]
    accessors = [
        pygltflib.Accessor(bufferView=0, componentType=5126, count=len(positions), type="VEC3",
                           min=positions.min(0).tolist(), max=positions.max(0).tolist()),
        pygltflib.Accessor(bufferView=1, componentType=5125, count=len(indices), type="SCALAR"),
        pygltflib.Accessor(bufferView=2, componentType=5123, count=len(positions), type="VEC4"),
        pygltflib.Accessor(bufferView=3, componentType=5126, count=len(positions), type="VEC4"),
        pygltflib.Accessor(bufferView=4, componentType=5126, count=len(joints), type="MAT4"),
    ]
    attributes = pygltflib.Attributes(POSITION=0, JOINTS_0=2, WEIGHTS_0=3 if weights else None)
    meshes = [pygltflib.Mesh(name="body", primitives=[pygltflib.Primitive(attributes=attributes, indices=1)])]
    skin_list = [pygltflib.Skin(joints=list(range(len(joints))), inverseBindMatrices=4) for _ in range(skins)]
    for s in range(skins):
        nodes.append(pygltflib.Node(name=f"body{s}", mesh=0, skin=s))
        roots.append(len(nodes) - 1)
    doc = pygltflib.GLTF2(scene=0, scenes=[pygltflib.Scene(nodes=roots)], nodes=nodes, meshes=meshes,
                          accessors=accessors, bufferViews=views, skins=skin_list,
                          buffers=[pygltflib.Buffer(byteLength=int(offsets[-1]))], extensions=extensions or {})
    doc.set_binary_blob(b"".join(chunks))
    doc.save_binary(str(path))
    return path
