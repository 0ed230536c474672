"""Outputs: the file layout (layout.py, its one owner), formats (writers.py), the frame writer,
instance records, `check` and `export-coco`."""
