"""`hsi-render check DIR`: every expected output exists, opens, and has the right channels and
size. Works on one sequence's output folder or on a batch folder of them."""
import json
from pathlib import Path

from .writers import EXR_CHANNELS

_SOURCE = {name: src for name, (src, _) in EXR_CHANNELS.items()}


def expected_channels(passes):
    names = []
    for name, src in _SOURCE.items():
        if src == "rgb" and "rgb" in passes:
            names.append(name)
        elif src == "alpha" and ("rgb" in passes or "alpha" in passes):
            names.append(name)
        elif src in passes and src not in ("rgb", "alpha"):
            names.append(name)
    return names


def check_sequence(seq_dir):
    """-> list of problems (strings) for one sequence output folder."""
    import OpenEXR

    seq_dir = Path(seq_dir)
    problems = []
    for name in ("camera.json", "labels.json", "meta.json"):
        if not (seq_dir / name).is_file():
            problems.append(f"{seq_dir.name}: missing {name}")
    if problems:
        return problems
    cams = json.loads((seq_dir / "camera.json").read_text())
    meta = json.loads((seq_dir / "meta.json").read_text())
    width, height = cams["width"], cams["height"]
    want = set(expected_channels(meta["passes"]))
    frames = [f["frame"] for f in cams["frames"]]
    if isinstance(meta.get("frames"), list) and len(meta["frames"]) == 2 and len(frames) > 1:
        lo, hi = meta["frames"]
        frames = [t for t in frames if lo <= t <= hi]
    for t in frames:
        path = seq_dir / "exr" / f"{t:06d}.exr"
        if not path.is_file():
            problems.append(f"{seq_dir.name}: frame {t}: missing {path.name}")
            continue
        try:
            with OpenEXR.File(str(path), separate_channels=True) as exr:
                channels = exr.channels()
                missing = want - set(channels)
                if missing:
                    problems.append(f"{seq_dir.name}: frame {t}: channels {sorted(missing)} missing")
                for name, ch in channels.items():
                    if ch.pixels.shape[:2] != (height, width):
                        problems.append(f"{seq_dir.name}: frame {t}: channel {name} is {ch.pixels.shape[:2]}, "
                                        f"expected {(height, width)}")
                        break
        except Exception as exc:
            problems.append(f"{seq_dir.name}: frame {t}: corrupt {path.name} ({exc})")
        if "rgb" in meta["passes"] and not (seq_dir / "rgb" / f"{t:06d}.png").is_file():
            problems.append(f"{seq_dir.name}: frame {t}: missing rgb/{t:06d}.png")
    return problems


def check_output(out_dir):
    out_dir = Path(out_dir)
    if (out_dir / "camera.json").is_file():
        seq_dirs = [out_dir]
    else:
        seq_dirs = sorted(p for p in out_dir.iterdir()
                          if p.is_dir() and ((p / ".done").is_dir() or (p / "camera.json").is_file()))
    problems = []
    for seq_dir in seq_dirs:
        problems += check_sequence(seq_dir)
    if not seq_dirs:
        problems.append(f"{out_dir}: no rendered sequences found")
    return seq_dirs, problems
