"""`hsi-render check DIR`: every expected output exists, opens, and has the right channels and
size. Works on one sequence's output folder or on a batch folder of them."""
from pathlib import Path

from scenes.errors import InputError

from .dataset import RenderedSequence, read_failures
from .layout import BatchFiles, sequence_folders


def check_sequence(seq_dir):
    """-> list of problems (strings) for one sequence output folder. It reads the output as every
    reader does (render/output/dataset.py: no link followed, headers checked before decoding)."""
    seq = RenderedSequence(seq_dir)
    files, seq_dir = seq.files, seq.files.root
    problems = [f"{seq_dir.name}: missing {path.name}" for path in (files.camera_json, files.labels_json, files.meta_json)
                if not path.is_file()]
    if problems:
        return problems
    try:
        meta, cams = seq.meta, seq.camera_file
        width, height = int(cams["width"]), int(cams["height"])
        if [width, height] != meta.get("resolution", [width, height]):
            raise InputError(f"is {width}x{height}, meta.json's resolution {meta['resolution']}", file=files.camera_json)
        seq.cameras  # every K and world_to_camera finite: NaN or inf would reach strict JSON readers (export-bop)
        lo, hi = meta["frames"]  # the rendered range; camera.json may hold the neighbours' cameras too
        frames = [int(f["frame"]) for f in cams["frames"] if lo <= int(f["frame"]) <= hi]
        passes = meta["passes"]
        problems += _character_problems(seq_dir.name, meta.get("character"))
    except InputError as exc:
        return [f"{seq_dir.name}: {exc}"]
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        return [f"{seq_dir.name}: corrupt {files.camera_json.name} or {files.meta_json.name} ({type(exc).__name__}: {exc})"]
    for t in frames:
        path = files.exr(t)
        if not path.is_file() and not path.is_symlink():
            problems.append(f"{seq_dir.name}: frame {t}: missing {path.name}")
            continue
        try:
            seq.frame(t).exr
        except InputError as exc:  # damaged, or another size or channels than meta.json says
            reason = str(exc).split(": ", 1)[-1]
            damaged = "corrupt " if reason.startswith("cannot read") else ""
            problems.append(f"{seq_dir.name}: frame {t}: {damaged}{path.name}: {reason}")
        if "amodal" in passes and not files.amodal(t).is_file():
            problems.append(f"{seq_dir.name}: frame {t}: missing {files.amodal(t).relative_to(seq_dir)}")
        images = list(files.pngs(passes, t))
        sensor = (meta.get("camera_effects") or {}).get("sensor")
        if sensor is not None and "rgb" in passes:  # the camera image beside the linear one
            images.append(files.camera_image(t, sensor.get("jpeg_quality") is not None))
        for image in images:
            problem = _image_problem(seq, image, width, height)
            if problem:
                problems.append(f"{seq_dir.name}: frame {t}: {image.relative_to(seq_dir)} {problem}")
    return problems


def _character_problems(name, record):
    """meta.json's character QC problems (render/pipeline/character_qc.py), one line each: a
    record, or {person: record} with several people."""
    if not isinstance(record, dict):
        return []
    records = {None: record} if "qc" in record else record
    out = []
    for person, rec in records.items():
        problems = rec.get("qc", {}).get("problems", []) if isinstance(rec, dict) else []
        for problem in problems if isinstance(problems, list) else []:
            out.append(f"{name}: character{'' if person is None else f' of {person}'}: {str(problem)[:300]}")
    return out


def _image_problem(seq, path, width, height):
    """None if the PNG or JPEG decodes completely at the frame's size (verify() alone misses
    truncation); its header's size is checked before it is decoded, and a link is not opened."""
    from PIL import Image

    if not path.is_file() and not path.is_symlink():
        return "missing"
    try:
        source = seq.readable(path)
    except InputError as exc:
        return str(exc).split(": ", 1)[-1]
    try:
        with Image.open(source) as image:
            if image.size != (width, height):
                return f"is {image.size[0]}x{image.size[1]}, expected {width}x{height}"
            image.load()
    except Exception as exc:  # PIL raises many kinds for damaged files (a forged size: DecompressionBombError)
        return f"corrupt ({type(exc).__name__})"
    return None


def batch_failures(out_dir):
    """One problem line per unit a batch's failures.json lists (a sequence whose prepare step
    failed has no folder to check, so only this file tells of it)."""
    path = BatchFiles(out_dir).failures
    if not path.is_file():
        return []
    try:
        failures = read_failures(path)
    except InputError as exc:
        return [str(exc)]
    return [f"{f['unit']['name']}: batch unit {f['unit']['kind']}"
            + (f" [{f['unit'].get('start', '?')}:{f['unit'].get('stop', '?')}]" if f["unit"]["kind"] == "chunk" else "")
            + f" failed: {f['error']}" for f in failures]


def check_output(out_dir):
    """(sequence folders, problems) of a render or batch output folder."""
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        raise InputError("output folder to check not found", file=out_dir)
    links = []
    seq_dirs = sequence_folders(out_dir, links)
    problems = batch_failures(out_dir) + [f"{link}: a linked sequence folder, never followed" for link in links]
    for seq_dir in seq_dirs:
        problems += check_sequence(seq_dir)
    if not seq_dirs:
        problems.append(f"{out_dir}: no rendered sequences found")
    return seq_dirs, problems
