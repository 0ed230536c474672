"""Exact ground truth from pixel-centre rays: the per-frame passes (passes.py), motion and
occlusion (motion.py), per-instance records (instances.py), the depth previews' scale
(depth_range.py)."""
