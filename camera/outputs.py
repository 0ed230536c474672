"""camera_plan.json and the plan's plots (θ over time, top-down map, heat map); camera.json
itself is written by whoever decides the frames (camera.pinhole.cameras_json)."""
from pathlib import Path

import numpy as np

from scenes.io_utils import atomic_path, write_json
from scenes.output_names import CAMERA_PLAN, CAMERA_PLOTS, PLOTS_DIR


def write_plan(out_dir, result, assembler, plot=True):
    """camera_plan.json (the planner's record, θ(t), the top-down map) under out_dir, and its
    plots on request."""
    out_dir = Path(out_dir)
    plan = dict(result.plan)
    plan["timings"] = result.timings
    plan["theta_per_frame"] = np.asarray(result.theta, float).tolist()  # the spline θ(t), radians
    footprints = _footprints(assembler)  # hulls of every part: once, for the map and its plot
    plan["map"] = top_down_map(result, footprints)
    write_json(out_dir / CAMERA_PLAN, plan)
    if plot:
        plot_plan(out_dir, result, footprints)


def _footprints(assembler):
    """[(class, outline (N, 2))]: each part's outline seen from above (floor and ceiling left out)."""
    from scipy.spatial import ConvexHull, QhullError

    out = []
    for inst, part, verts in assembler.world_parts(0):
        if inst.class_name in ("floor", "ceiling"):
            continue
        try:
            hull = ConvexHull(verts[:, :2])
            out.append((inst.class_name, verts[np.append(hull.vertices, hull.vertices[0]), :2]))
        except (QhullError, ValueError):
            continue
    return out


def top_down_map(result, footprints):
    """The plan seen from above, for viewers: part outlines, the human's path, the camera's."""
    eyes = np.array([c.center for c in result.cameras])
    return {"outlines": [np.round(o, 4).tolist() for _, o in footprints],
            "human": np.round(result.origin[:, :2], 4).tolist(), "camera": np.round(eyes[:, :2], 4).tolist()}


def _save(fig, path):
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")


def plot_plan(out_dir, result, footprints):
    """The plan's plots under out_dir/plots: θ over time, the top-down map, the visibility heat
    map."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plan = result.plan
    keys = np.array(plan["keyframes"])
    angles = np.array(plan["proposal_angles"])
    chosen = np.array(plan["chosen"])
    fig, ax = plt.subplots(figsize=(8, 3))
    ax.plot(np.arange(len(result.theta)), np.degrees(result.theta), label="spline θ(t)")
    ax.plot(keys, np.degrees(np.unwrap(angles[chosen])), "o", label="keyframe choice")
    ax.set_xlabel("frame"); ax.set_ylabel("θ (deg, human frame, unwrapped)"); ax.legend()
    _save(fig, out_dir / PLOTS_DIR / CAMERA_PLOTS["theta"]); plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 6))
    for _, outline in footprints:
        ax.plot(outline[:, 0], outline[:, 1], "-", color="0.55", lw=0.8)
    eyes = np.array([c.center for c in result.cameras])
    ax.plot(result.origin[:, 0], result.origin[:, 1], "-", color="tab:red", label="human (root on floor)")
    ax.plot(eyes[:, 0], eyes[:, 1], "-", color="tab:blue", label="camera")
    ax.plot(eyes[keys, 0], eyes[keys, 1], "o", color="tab:blue", ms=4)
    ax.set_aspect("equal"); ax.legend(loc="upper right"); ax.set_title("top-down (world x, y, m)")
    _save(fig, out_dir / PLOTS_DIR / CAMERA_PLOTS["map"]); plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 3.5))
    counts = np.array(plan["visible_counts"], float)
    counts[~np.array(plan["valid"])] = np.nan
    im = ax.imshow(counts.T, aspect="auto", origin="lower", cmap="viridis",
                   extent=(-0.5, len(keys) - 0.5, -0.5, len(angles) - 0.5))
    ax.plot(np.arange(len(keys)), chosen, "r.-", label="chosen")
    ax.set_xlabel("keyframe"); ax.set_ylabel("proposal"); ax.legend(loc="upper right")
    fig.colorbar(im, ax=ax, label="visible hand joints (blank = invalid)")
    _save(fig, out_dir / PLOTS_DIR / CAMERA_PLOTS["visibility"]); plt.close(fig)
