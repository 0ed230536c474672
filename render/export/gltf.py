"""`hsi-render export`: one assembled frame as a .glb, one node per instance named as in
labels.json, in glTF's own convention (+Y up: world (x, y, z) -> (x, z, −y)), metres. A human
with a `character` is its posed character; the SMPL-X body of its labels is `<name>.smplx`."""
import numpy as np
import trimesh

from scenes.conventions import Z_UP_TO_Y_UP, transform_points
from scenes.io_utils import atomic_path


def _material(part_material):
    color = np.clip(np.append(part_material.base_color, 1.0), 0, 1)
    return trimesh.visual.material.PBRMaterial(baseColorFactor=(color * 255).astype(np.uint8),
                                               roughnessFactor=part_material.roughness,
                                               metallicFactor=part_material.metallic)


def frame_scene(assembler, frame) -> trimesh.Scene:
    """One assembled frame as a trimesh Scene in glTF's +Y-up convention (world (x, y, z) -> (x,
    z, -y)), metres."""
    scene = trimesh.Scene()
    for inst in assembler.instances:
        mats = inst.part_transforms(frame)
        pieces = []
        for part, m in zip(inst.parts, mats):
            mesh = trimesh.Trimesh(transform_points(Z_UP_TO_Y_UP @ m, part.vertices), part.faces, process=False)
            mesh.visual = trimesh.visual.TextureVisuals(material=_material(part.material))
            pieces.append(mesh)
        merged = pieces[0] if len(pieces) == 1 else trimesh.util.concatenate(pieces)
        scene.add_geometry(merged, node_name=inst.name, geom_name=inst.name)
    for person in assembler.people:
        body, human = person.body(frame), person.human
        mesh = trimesh.Trimesh(transform_points(Z_UP_TO_Y_UP, body.vertices), person.body_model.faces,
                               process=False)
        if person.character is None:
            scene.add_geometry(mesh, node_name=human.name, geom_name=human.name)
        else:  # the character is the person; the SMPL-X body its labels come from beside it
            scene.add_geometry(mesh, node_name=f"{human.name}.smplx", geom_name=f"{human.name}.smplx")
            (vertices, _), = person.posed_character([frame])
            pieces = [trimesh.Trimesh(transform_points(Z_UP_TO_Y_UP, v), m.faces, process=False)
                      for v, m in zip(vertices, person.character.meshes)]
            character = pieces[0] if len(pieces) == 1 else trimesh.util.concatenate(pieces)
            scene.add_geometry(character, node_name=human.name, geom_name=human.name)
    return scene


def export_frame(assembler, frame, path):
    """Write frame t of the assembled sequence as a .glb; returns its path."""
    scene = frame_scene(assembler, frame)
    with atomic_path(path) as tmp:
        scene.export(tmp, file_type="glb")
    return path
