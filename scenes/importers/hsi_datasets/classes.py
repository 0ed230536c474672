"""The datasets' object names -> the project's classes (scenes/classes.py), by the first
matching substring; the dataset's own name is kept in labels.json."""

OBJECT_RULES = (
    ("lamp", "light"), ("cup", "cup"), ("mug", "cup"), ("glass", "cup"), ("bottle", "bottle"),
    ("phone", "phone"), ("mouse", "mouse"), ("keyboard", "keyboard"), ("laptop", "laptop"), ("book", "book"),
    ("vase", "vase"), ("pen", "pen"), ("bag", "handbag"), ("suitcase", "handbag"), ("stool", "rigid_chair"),
    ("chair", "rigid_chair"), ("table", "table"), ("desk", "table"), ("sofa", "sofa"), ("bed", "bed"),
    ("microwave", "microwave"), ("oven", "oven"), ("cabinet", "cabinet"), ("drawer", "drawer"), ("door", "door"),
)


def object_class(name: str) -> str:
    n = (name or "").lower()
    return next((cls for needle, cls in OBJECT_RULES if needle in n), "other")
