"""Exporters: a rendered dataset, read through render/output/ (layout, loader), in the layouts
trainers read unchanged: hmr.py (BEDLAM-style HMR labels), bop.py (BOP), trumans.py (the
TRUMANS release)."""
