"""3D-FRONT's names -> the project's semantic classes (scenes/classes.py). The original names
are kept per instance in labels.json, so the mapping loses nothing."""

# mesh[].type by the dataset toolbox's substring rule ("ceil", "floor", "wall"), then doors and
# windows, which the classes keep apart; everything else (slabs, beams, pockets) is other.
ARCHITECTURE_KINDS = (("ceil", "ceiling"), ("floor", "floor"), ("wall", "wall"), ("door", "door"),
                      ("window", "window"))
KIND_CLASS = {"floor": "floor", "ceiling": "ceiling", "wall": "wall", "door": "door", "window": "other",
              "other": "other"}

# 3D-FUTURE categories, lower-cased, by the first substring that matches: order matters
# ("Footstool / Sofastool / Bed End Stool" is a stool, "Sideboard / Side Cabinet / Console
# Table" a cabinet, "Nightstand" neither bed nor table).
FURNITURE_RULES = (
    ("lamp", "light"), ("chandelier", "light"), ("light", "light"),
    ("stool", "rigid_chair"),
    ("nightstand", "cabinet"), ("wardrobe", "cabinet"), ("cabinet", "cabinet"), ("shelf", "cabinet"),
    ("bookcase", "cabinet"), ("armoire", "cabinet"), ("sideboard", "cabinet"), ("tv stand", "cabinet"),
    ("chest", "cabinet"),
    ("table", "table"), ("desk", "table"),
    ("sofa", "sofa"), ("couch", "sofa"), ("loveseat", "sofa"),
    ("chair", "rigid_chair"), ("bench", "rigid_chair"),
    ("bed", "bed"),
    ("vase", "vase"), ("book", "book"),
)


def architecture_kind(mesh_type: str) -> str:
    t = (mesh_type or "").lower()
    return next((kind for needle, kind in ARCHITECTURE_KINDS if needle in t), "other")


def furniture_class(category: str) -> str:
    c = (category or "").lower()
    return next((cls for needle, cls in FURNITURE_RULES if needle in c), "other")
