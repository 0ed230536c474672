"""What a rendered sequence folder should hold by its own meta.json and labels but does not:
frames' EXRs or RGB PNGs, the camera plan, annotations, the depth legend. The viewer warns of
each and marks the page, so an absence never shows as a value (a black frame, "fixed camera",
"contact frames 0")."""
from ..output.layout import plan_files

# annotate/'s files a sequence with a human has (annotate/export.py), and what the page loses
HUMAN_ANNOTATIONS = {"contact": "contact frames and vertices", "keypoints": "keypoints and hand visibility"}


def frame_ranges(frames):
    """[3, 4, 5, 9] -> '3-5, 9'."""
    runs, out = [], []
    for t in sorted(frames):
        if runs and t == runs[-1][1] + 1:
            runs[-1][1] = t
        else:
            runs.append([t, t])
    for a, b in runs:
        out.append(str(a) if a == b else f"{a}-{b}")
    return ", ".join(out)


def missing_frames(seq):
    """{'exr': [frames], 'rgb': [frames]}: frames meta.json says were rendered, without their
    EXR, and (with the rgb pass) frames with an EXR but no RGB PNG."""
    meta = seq.meta
    on_disk = set(seq.frames)
    lo_hi = meta.get("frames") or []
    expected = set(range(int(lo_hi[0]), int(lo_hi[1]) + 1)) if len(lo_hi) == 2 else on_disk
    out = {"exr": sorted(expected - on_disk), "rgb": []}
    if "rgb" in (meta.get("passes") or []):
        out["rgb"] = [t for t in sorted(on_disk) if not seq.files.rgb(t).is_file()]
    return out


def plan_missing(seq):
    """The camera was planned (meta.json `camera_planned`) but no camera_plan.json is there."""
    return bool(seq.meta.get("camera_planned")) and not any(p.is_file() for p in plan_files(seq.root))


def missing_outputs(seq):
    """One line per missing thing, each naming the file and what the page cannot show."""
    meta, files, lines = seq.meta, seq.files, []
    frames = missing_frames(seq)
    if frames["exr"]:
        lines.append(f"{files.exr_dir.name}/: {len(frames['exr'])} frame(s) missing "
                     f"({frame_ranges(frames['exr'])}): not shown")
    if frames["rgb"]:
        lines.append(f"{files.rgb(0).parent.name}/: the RGB PNG of {len(frames['rgb'])} frame(s) missing "
                     f"({frame_ranges(frames['rgb'])})")
    if plan_missing(seq):
        lines.append(f"{plan_files(seq.root)[0].name} missing: the camera was planned, its plan cannot be shown")
    has_human = any(v.get("class") == "human" for v in seq.labels.get("instances", {}).values())
    if has_human:
        for name, what in HUMAN_ANNOTATIONS.items():
            if seq.annotation(name) is None:
                path = getattr(files, name)
                lines.append(f"{path.relative_to(seq.root)} missing: {what} unknown")
    if "depth" in (meta.get("passes") or []) and not seq.files.depth_legend.is_file():
        lines.append(f"{seq.files.depth_legend.relative_to(seq.root)} missing: no depth colour bar")
    return lines
