"""`hsi-render check DIR`: every expected output exists, opens, and has the right channels and
size. Works on one sequence's output folder or on a batch folder of them."""
import json
from pathlib import Path

from scenes.errors import InputError

from .layout import SequenceFiles, channels_for, sequence_folders


def check_sequence(seq_dir):
    """-> list of problems (strings) for one sequence output folder."""
    import OpenEXR

    files = SequenceFiles(seq_dir)
    seq_dir = files.root
    problems = [f"{seq_dir.name}: missing {path.name}" for path in (files.camera_json, files.labels_json, files.meta_json)
                if not path.is_file()]
    if problems:
        return problems
    try:
        cams = json.loads(files.camera_json.read_text())
        meta = json.loads(files.meta_json.read_text())
        width, height = int(cams["width"]), int(cams["height"])
        denoised = (meta.get("denoise") or {}).get("denoiser", "none") != "none"
        want = set(channels_for(meta["passes"], denoised))
        lo, hi = meta["frames"]  # the rendered range; camera.json may hold the neighbours' cameras too
        frames = [int(f["frame"]) for f in cams["frames"] if lo <= int(f["frame"]) <= hi]
    except (ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
        return [f"{seq_dir.name}: corrupt camera.json or meta.json ({type(exc).__name__}: {exc})"]
    for t in frames:
        path = files.exr(t)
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
        if "amodal" in meta["passes"] and not files.amodal(t).is_file():
            problems.append(f"{seq_dir.name}: frame {t}: missing {files.amodal(t).relative_to(seq_dir)}")
        for png in files.pngs(meta["passes"], t):
            problem = _png_problem(png, width, height)
            if problem:
                problems.append(f"{seq_dir.name}: frame {t}: {png.relative_to(seq_dir)} {problem}")
    return problems


def _png_problem(path, width, height):
    """None if the PNG decodes completely at the frame's size (verify() alone misses truncation)."""
    from PIL import Image

    if not path.is_file():
        return "missing"
    try:
        with Image.open(path) as image:
            image.load()
            if image.size != (width, height):
                return f"is {image.size[0]}x{image.size[1]}, expected {width}x{height}"
    except Exception as exc:  # PIL raises many kinds for damaged files
        return f"corrupt ({type(exc).__name__})"
    return None


def check_output(out_dir):
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        raise InputError("output folder to check not found", file=out_dir)
    seq_dirs = sequence_folders(out_dir)
    problems = []
    for seq_dir in seq_dirs:
        problems += check_sequence(seq_dir)
    if not seq_dirs:
        problems.append(f"{out_dir}: no rendered sequences found")
    return seq_dirs, problems
