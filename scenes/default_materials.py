"""What a part looks like when its file and the manifest gave no material: a per-class colour."""
from scenes.importers.meshes import Material

# Linear RGB base colours for parts whose mesh file gives no material.
CLASS_BASE_COLOR = {
    "human": (0.62, 0.40, 0.30), "floor": (0.45, 0.40, 0.35), "wall": (0.75, 0.73, 0.70),
    "ceiling": (0.8, 0.8, 0.8), "table": (0.40, 0.25, 0.14), "sofa": (0.35, 0.12, 0.10),
    "bed": (0.7, 0.7, 0.75), "cabinet": (0.55, 0.42, 0.30), "drawer": (0.55, 0.42, 0.30),
    "bottle": (0.1, 0.45, 0.2), "cup": (0.8, 0.8, 0.8),
}
DEFAULT_COLOR = (0.6, 0.6, 0.6)


def effective_material(material, class_name):
    """(material, base colour) as rendered: the class default where nothing was given."""
    default = CLASS_BASE_COLOR.get(class_name, DEFAULT_COLOR)
    if material is None:
        return Material(base_color=default), default
    return material, (material.base_color if material.given else default)
