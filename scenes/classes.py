"""The semantic class table: 20 TRUMANS object types (appendix B.3) plus scene classes.

Ids are stable: append new classes at the end, never renumber. 0 is background.
"""
from scenes.errors import InputError

# (id, name, articulated) — articulated per B.3 ([a] vs [r]); scene classes are not objects.
CLASS_TABLE = (
    (0, "background", False),
    (1, "articulated_chair", True),
    (2, "rigid_chair", False),
    (3, "table", False),
    (4, "sofa", False),
    (5, "bed", False),
    (6, "book", True),
    (7, "pen", False),
    (8, "phone", False),
    (9, "mouse", False),
    (10, "keyboard", False),
    (11, "handbag", False),
    (12, "vase", False),
    (13, "cup", False),
    (14, "bottle", False),
    (15, "laptop", True),
    (16, "oven", True),
    (17, "drawer", True),
    (18, "cabinet", True),
    (19, "microwave", True),
    (20, "door", True),
    (21, "human", False),
    (22, "floor", False),
    (23, "wall", False),
    (24, "ceiling", False),
    (25, "other", False),
    (26, "light", False),   # emitter geometry (area lights): hit by rays, so it gets an id
)
_BY_NAME = {name: cid for cid, name, _ in CLASS_TABLE}
_BY_ID = {cid: name for cid, name, _ in CLASS_TABLE}
ARTICULATED = {name for _, name, art in CLASS_TABLE if art}
OBJECT_CLASSES = [name for cid, name, _ in CLASS_TABLE if 1 <= cid <= 20]


def class_id(name: str, *, file=None, field=None) -> int:
    try:
        return _BY_NAME[name]
    except KeyError:
        known = ", ".join(n for _, n, _ in CLASS_TABLE[1:])
        raise InputError(f"unknown class '{name}'; known classes: {known}", file=file, field=field) from None


def class_name(cid: int) -> str:
    return _BY_ID[cid]


def classes_json() -> dict:
    """{"<id>": "<name>"} as labels.json stores it."""
    return {str(cid): name for cid, name, _ in CLASS_TABLE}
