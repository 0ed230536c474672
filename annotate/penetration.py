"""Penetration statistics (TRUMANS Fig. A3): per frame max/mean/median depth of penetrating
vertices; per sequence (or dataset) the fraction of frames below each threshold and the frame
counts per depth range."""
import numpy as np

from scenes.io_utils import atomic_path

THRESHOLDS_M = np.round(np.arange(0.0, 0.1001, 0.005), 4)     # x-axis of the curve
RANGES_M = ((0.0, 0.005), (0.005, 0.01), (0.01, 0.02), (0.02, 0.05), (0.05, 0.1), (0.1, np.inf))


def frame_stats(signed_distance):
    """signed_distance (V,) (negative inside) -> dict of depths (m) over penetrating vertices."""
    depth = -signed_distance[signed_distance < 0]
    if len(depth) == 0:
        return {"count": 0, "max": 0.0, "mean": 0.0, "median": 0.0}
    return {"count": int(len(depth)), "max": float(depth.max()), "mean": float(depth.mean()),
            "median": float(np.median(depth))}


def summary(per_frame):
    """per_frame: list of frame_stats dicts -> curve and bar-chart data for max/mean/median."""
    out = {"thresholds_m": THRESHOLDS_M.tolist(),
           "ranges_m": [[lo, None if np.isinf(hi) else hi] for lo, hi in RANGES_M], "frames": len(per_frame)}
    for key in ("max", "mean", "median"):
        values = np.array([f[key] for f in per_frame])
        out[f"fraction_below_{key}"] = [float((values <= th).mean()) if len(values) else 0.0 for th in THRESHOLDS_M]
        out[f"frames_per_range_{key}"] = [int(((values >= lo) & (values < hi)).sum()) for lo, hi in RANGES_M]
    return out


def plot(summary_data, path_prefix):
    """Two PNGs like Fig. A3: the fraction-below curve and the per-range bar chart."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    th = np.array(summary_data["thresholds_m"]) * 100
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for key in ("max", "mean", "median"):
        ax.plot(th, summary_data[f"fraction_below_{key}"], label=key)
    ax.set_xlabel("penetration threshold (cm)"); ax.set_ylabel("fraction of frames below"); ax.legend()
    ax.set_ylim(0, 1.02)
    with atomic_path(f"{path_prefix}_curve.png") as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    labels = [f"{lo * 100:g}-{'∞' if hi is None else f'{hi * 100:g}'}" for lo, hi in summary_data["ranges_m"]]
    x = np.arange(len(labels))
    for i, key in enumerate(("max", "mean", "median")):
        ax.bar(x + (i - 1) * 0.27, summary_data[f"frames_per_range_{key}"], 0.27, label=key)
    ax.set_xticks(x, labels); ax.set_xlabel("penetration range (cm)"); ax.set_ylabel("frames"); ax.legend()
    with atomic_path(f"{path_prefix}_bars.png") as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
