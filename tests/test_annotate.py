"""Contact (B.6) and penetration against analytic geometry."""
import numpy as np
import pytest
import trimesh

from annotate import penetration
from annotate.contact import ContactAnnotator, ContactConfig
from scenes.assembler import SceneAssembler
from scenes.sequence.manifest import load_sequence
from tests.conftest import write_yaml


def _assembler(tmp_path, meshes):
    static = []
    for name, mesh in meshes.items():
        mesh.export(tmp_path / f"{name}.obj")
        static.append({"name": name, "class": "other", "mesh": f"{name}.obj"})
    return SceneAssembler(load_sequence(write_yaml(tmp_path / "s.yaml", {"name": "c", "frames": 1, "static": static})))


def _box_sdf(p, half):
    q = np.abs(p) - half
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


def test_signed_distance_and_inside_for_a_box_and_a_sphere(tmp_path):
    box = trimesh.creation.box(extents=[0.4, 0.6, 0.8])
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.3)
    sphere.apply_translation([2.0, 0, 0])
    annotator = ContactAnnotator(_assembler(tmp_path, {"box": box, "ball": sphere}),
                                 ContactConfig(distance_threshold=0.05))
    rng = np.random.default_rng(0)
    near_box = rng.uniform(-0.25, 0.25, (400, 3)) * [1, 1.4, 1.8]
    near_ball = rng.normal(size=(400, 3))
    near_ball = near_ball / np.linalg.norm(near_ball, axis=1, keepdims=True) * rng.uniform(0.2, 0.34, (400, 1)) + [2, 0, 0]
    points = np.vstack([near_box, near_ball])
    normals = np.tile([0, 0, 1.0], (len(points), 1))
    result = annotator.label(points, normals, 0)
    box_sd = _box_sdf(near_box, np.array([0.2, 0.3, 0.4]))
    ball_sd = np.linalg.norm(near_ball - [2, 0, 0], axis=1) - 0.3
    in_band = np.abs(box_sd) <= 0.05
    np.testing.assert_allclose(result.signed_distance[:400][in_band | (box_sd < 0)], box_sd[in_band | (box_sd < 0)], atol=1e-5)
    band = (ball_sd <= 0.05)
    np.testing.assert_allclose(result.signed_distance[400:][band], ball_sd[band], atol=2e-3)  # icosphere facets
    # Inside => contact with that instance, whatever the normal.
    assert (result.instance[:400][box_sd < -1e-4] == 1).all()
    assert (result.instance[400:][ball_sd < -3e-3] == 2).all()
    assert not result.contact[:400][box_sd > 0.051].any()


@pytest.mark.parametrize("angle_deg, expected", [(59.0, True), (61.0, False)])
def test_sixty_degree_rule(tmp_path, angle_deg, expected):
    """A point 1 cm above a box's top face; the vector to the surface is −z. Its normal makes
    angle_deg with −z: in contact only under 60°."""
    box = trimesh.creation.box(extents=[1, 1, 1])
    annotator = ContactAnnotator(_assembler(tmp_path, {"box": box}), ContactConfig(distance_threshold=0.02))
    a = np.radians(angle_deg)
    normal = np.array([[np.sin(a), 0, -np.cos(a)]])
    result = annotator.label(np.array([[0.1, 0.1, 0.51]]), normal, 0)
    assert result.contact[0] == expected
    assert result.signed_distance[0] == pytest.approx(0.01, abs=1e-6)


def test_beyond_the_distance_threshold_is_no_contact(tmp_path):
    annotator = ContactAnnotator(_assembler(tmp_path, {"box": trimesh.creation.box(extents=[1, 1, 1])}),
                                 ContactConfig(distance_threshold=0.02))
    result = annotator.label(np.array([[0, 0, 0.519], [0, 0, 0.521]]), np.array([[0, 0, -1.0]] * 2), 0)
    assert result.contact.tolist() == [True, False]


def test_non_watertight_mesh_warns_and_keeps_a_robust_sign(tmp_path, caplog):
    box = trimesh.creation.box(extents=[1, 1, 1])
    top = np.flatnonzero(box.face_normals[:, 2] > 0.9)
    open_box = trimesh.Trimesh(box.vertices, np.delete(box.faces, top, axis=0), process=False)
    annotator = ContactAnnotator(_assembler(tmp_path, {"bin": open_box}))
    assert annotator.non_watertight == ["bin[0]"]
    inside = np.array([[0.0, 0.0, 0.0], [0.3, -0.2, -0.4], [0.0, 0.0, 0.45]])
    result = annotator.label(inside, np.tile([0, 0, 1.0], (3, 1)), 0)
    assert (result.signed_distance < 0).all() and result.contact.all()
    outside = annotator.label(np.array([[0.0, 0.0, 0.56], [0.0, 0.58, 0.0]]), np.tile([0, 0, 1.0], (2, 1)), 0)
    assert (outside.signed_distance > 0).all()


def test_contact_class_filter(tmp_path):
    box = trimesh.creation.box(extents=[1, 1, 1])
    annotator = ContactAnnotator(_assembler(tmp_path, {"box": box}), ContactConfig(classes=("table",)))
    assert annotator.targets == []
    assert not annotator.label(np.zeros((1, 3)), np.array([[0, 0, 1.0]]), 0).contact.any()


def test_penetration_statistics_on_known_depths():
    sd = np.array([0.1, -0.01, -0.03, 0.0, -0.02], np.float32)
    stats = penetration.frame_stats(sd)
    assert stats["count"] == 3
    assert stats["max"] == pytest.approx(0.03) and stats["mean"] == pytest.approx(0.02)
    assert stats["median"] == pytest.approx(0.02)
    summary = penetration.summary([stats, penetration.frame_stats(np.array([0.5]))])
    i = summary["thresholds_m"].index(0.02)
    assert summary["fraction_below_max"][i] == 0.5  # 0.03 > 0.02, 0.0 <= 0.02
    assert sum(summary["frames_per_range_mean"]) == 2


def test_demo_contacts_are_plausible(demo_assembler):
    annotator = ContactAnnotator(demo_assembler)
    floor = demo_assembler.instance("floor").id
    result = annotator.frame(0)
    assert (result.instance == floor).sum() > 10   # the feet
    body = demo_assembler.body(0)
    touching = body.vertices[result.instance == floor]
    assert touching[:, 2].max() < 0.03


def test_inside_a_box_of_unwelded_faces_is_contact(tmp_path):
    """B.6 (i): a vertex inside an object's mesh is in contact. The demo's floor is a closed
    6 x 6 x 0.1 m box; here its faces share no vertices (as OBJ exports may split them), so
    unwelded it is open pieces, none enclosing anything alone. Feet 0.7-4.3 mm into it were not in contact; a vertex
    deeper than the band gets its exact depth too."""
    box = trimesh.creation.box(extents=[6, 6, 0.1])
    box.apply_translation([0, 0, -0.05])
    unwelded = trimesh.Trimesh(box.vertices[box.faces].reshape(-1, 3), np.arange(36).reshape(12, 3), process=False)
    annotator = ContactAnnotator(_assembler(tmp_path, {"floor": unwelded}), ContactConfig(distance_threshold=0.02))
    assert len(annotator.targets) == 12 and annotator.targets[0].inside_query is not None  # open pieces, one welded box
    points = np.array([[0.3, 0.2, -0.0007], [0.3, 0.2, -0.0043], [1.0, -2.0, -0.05], [0.3, 0.2, 0.01],
                       [0.3, 0.2, 0.05]])
    normals = np.tile([0, 0, 1.0], (len(points), 1))  # pointing away from the floor, as a sole's do
    result = annotator.label(points, normals, 0)
    assert result.contact.tolist() == [True, True, True, False, False]
    np.testing.assert_allclose(result.signed_distance[:3], [-0.0007, -0.0043, -0.05], atol=1e-5)
