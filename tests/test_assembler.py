"""Per-frame world state: transforms, articulation, body placement, glTF export."""
import numpy as np
import trimesh

from scenes.conventions import Y_UP_TO_Z_UP


def test_rigid_object_follows_its_pose_track(demo_assembler):
    bottle = demo_assembler.instance("bottle")
    for t in (0, 20, 39):
        world = bottle.part_transforms(t)[0]
        np.testing.assert_allclose(world, bottle.world_from_object[t] @ bottle.object_from_part[0])


def test_static_instances_share_one_transform(demo_assembler):
    table = demo_assembler.instance("table")
    np.testing.assert_array_equal(table.part_transforms(0), table.part_transforms(39))
    assert table.world_from_object.shape == (4, 4)


def test_cabinet_door_rotates_about_its_hinge(demo_assembler):
    """A door point's distance to the hinge axis is invariant; its angle changes by the joint value."""
    cab = demo_assembler.instance("cabinet")
    door = [i for i, p in enumerate(cab.parts) if "door" in p.name][0]
    values = np.load(demo_assembler.sequence.path.parent / "assets" / "cabinet" / "joints.npz")["door_hinge"]
    t_open = int(np.argmax(values))
    p0 = cab.part_transforms(0)[door] @ np.append(cab.parts[door].vertices[0], 1)
    p1 = cab.part_transforms(t_open)[door] @ np.append(cab.parts[door].vertices[0], 1)
    hinge = cab.part_transforms(0)[door] @ np.array([0, 0, 0, 1.0])
    r0, r1 = np.linalg.norm((p0 - hinge)[:2]), np.linalg.norm((p1 - hinge)[:2])
    np.testing.assert_allclose(r0, r1, atol=1e-9)
    a0 = np.arctan2(*(p0 - hinge)[:2][::-1]); a1 = np.arctan2(*(p1 - hinge)[:2][::-1])
    np.testing.assert_allclose(abs((a1 - a0 + np.pi) % (2 * np.pi) - np.pi), values[t_open], atol=1e-6)
    np.testing.assert_allclose(p0[2], p1[2], atol=1e-12)  # a vertical hinge keeps heights


def test_body_stands_on_the_floor_upright(demo_assembler):
    body = demo_assembler.body(0)
    assert abs(body.vertices[:, 2].min()) < 0.03  # feet on z = 0
    assert body.joints[15, 2] > body.joints[0, 2] > body.joints[7, 2]  # head > pelvis > ankle


def test_body_cache_is_consistent(demo_assembler):
    a = demo_assembler.body(33).vertices.copy()
    demo_assembler.forget_bodies()
    np.testing.assert_array_equal(demo_assembler.body(33).vertices, a)


def test_export_glb_names_nodes_and_converts_to_y_up(demo_assembler, tmp_path):
    from render.export.gltf import export_frame

    path = export_frame(demo_assembler, 10, tmp_path / "frame.glb")
    scene = trimesh.load(path, force="scene")
    names = {inst["name"] for inst in demo_assembler.sequence.labels()["instances"].values()}
    assert names <= set(scene.graph.nodes_geometry)
    body = demo_assembler.body(10).vertices
    exported = scene.geometry["human"].vertices
    np.testing.assert_allclose(exported, body @ np.linalg.inv(Y_UP_TO_Z_UP)[:3, :3].T, atol=1e-5)
    assert exported[:, 1].max() > 1.5  # up is +Y in glTF


def test_the_followed_person_is_the_one_whose_wrist_is_nearest_an_objects_surface():
    """A 2 m wide box (a wardrobe): one person's wrist 5.9 cm from its side face but 1 m from its
    centre, another's 13.5 cm in front of its face centre (nearer the centre): the first is
    followed, by the surface distance (the former rule, the origin, chose the second)."""
    from types import SimpleNamespace

    import trimesh

    from scenes.body.smplx_layout import JOINT_INDEX
    from scenes.people import followed_person

    box = trimesh.creation.box(extents=(2.0, 0.6, 2.0))
    part = SimpleNamespace(vertices=np.asarray(box.vertices), faces=np.asarray(box.faces))
    wardrobe = SimpleNamespace(dynamic=True, class_name="cabinet", parts=[part])
    place = np.eye(4)
    place[:3, 3] = (3.0, 0.0, 1.0)

    def person(name, wrist):
        joints = np.zeros((55, 3))
        joints[JOINT_INDEX["left_wrist"]] = joints[JOINT_INDEX["right_wrist"]] = wrist
        return SimpleNamespace(name=name, body_joints=lambda frames: np.tile(joints, (len(frames), 1, 1)))

    side = person("side", (3.0 + 1.0 + 0.059, 0.0, 1.0))       # beside the box's +x face
    front = person("front", (3.0 + 0.5, 0.3 + 0.135, 1.0))     # in front of its +y face, 0.5 m off centre
    gaps = {"side": 0.059, "front": 0.135}
    assert np.linalg.norm(np.array([4.059, 0, 1]) - place[:3, 3]) > np.linalg.norm(np.array([3.5, 0.435, 1]) - place[:3, 3])
    chosen = followed_person([front, side], None, [wardrobe], lambda inst, t: place[None], 4)
    assert chosen.name == min(gaps, key=gaps.get) == "side"
