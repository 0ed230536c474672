"""`hsi-render check DIR`: every expected output exists, opens, and has the right channels and
size. Works on one sequence's output folder or on a batch folder of them."""
import json
from pathlib import Path

import numpy as np

from scenes.errors import InputError

from .layout import BatchFiles, SequenceFiles, channels_for, sequence_folders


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
        if not isinstance(cams, dict) or not isinstance(meta, dict):
            raise TypeError("camera.json and meta.json must hold JSON objects")
        width, height = int(cams["width"]), int(cams["height"])
        denoised = (meta.get("denoise") or {}).get("denoiser", "none") != "none"
        want = set(channels_for(meta["passes"], denoised))
        lo, hi = meta["frames"]  # the rendered range; camera.json may hold the neighbours' cameras too
        frames = [int(f["frame"]) for f in cams["frames"] if lo <= int(f["frame"]) <= hi]
    except (ValueError, KeyError, TypeError, AttributeError, UnicodeDecodeError, RecursionError) as exc:
        return [f"{seq_dir.name}: corrupt {files.camera_json.name} or {files.meta_json.name} ({type(exc).__name__}: {exc})"]
    for entry in cams["frames"]:  # NaN or inf would reach strict JSON readers (export-bop) and the index
        try:
            finite = np.isfinite(np.asarray(entry["K"], float)).all() and \
                np.isfinite(np.asarray(entry["world_to_camera"], float)).all()
        except (KeyError, TypeError, ValueError):
            finite = False
        if not finite:
            problems.append(f"{seq_dir.name}: frame {entry.get('frame') if isinstance(entry, dict) else '?'}: "
                            f"{files.camera_json.name} has no finite K and world_to_camera")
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
        images = list(files.pngs(meta["passes"], t))
        sensor = (meta.get("camera_effects") or {}).get("sensor")
        if sensor is not None and "rgb" in meta["passes"]:  # the camera image beside the linear one
            images.append(files.camera_image(t, sensor.get("jpeg_quality") is not None))
        for image in images:
            problem = _image_problem(image, width, height)
            if problem:
                problems.append(f"{seq_dir.name}: frame {t}: {image.relative_to(seq_dir)} {problem}")
    return problems


def _image_problem(path, width, height):
    """None if the PNG or JPEG decodes completely at the frame's size (verify() alone misses
    truncation)."""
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


def batch_failures(out_dir):
    """One problem line per unit a batch's failures.json lists (a sequence whose prepare step
    failed has no folder to check, so only this file tells of it)."""
    path = BatchFiles(out_dir).failures
    if not path.is_file():
        return []
    try:
        failures = json.loads(path.read_text())
        return [f"{f['unit']['name']}: batch unit {f['unit']['kind']}"
                + (f" [{f['unit']['start']}:{f['unit']['stop']}]" if f["unit"]["kind"] == "chunk" else "")
                + f" failed: {f.get('error', 'unknown error')}" for f in failures]
    except (ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
        return [f"{path.name}: corrupt ({type(exc).__name__})"]


def check_output(out_dir):
    """(sequence folders, problems) of a render or batch output folder."""
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        raise InputError("output folder to check not found", file=out_dir)
    seq_dirs = sequence_folders(out_dir)
    problems = batch_failures(out_dir)
    for seq_dir in seq_dirs:
        problems += check_sequence(seq_dir)
    if not seq_dirs:
        problems.append(f"{out_dir}: no rendered sequences found")
    return seq_dirs, problems
