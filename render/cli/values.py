"""Argument types of the command line: every value is checked when it is parsed, so a mistake is
one line naming the option before any set-up starts (not a traceback, a SIGFPE at `--spp 0`, or
a 74 GiB allocation after 10 s of preparation)."""
import argparse
import math
import os
from pathlib import Path

# What the renderer holds per pixel, all frames' buffers together (RGB film and sample
# accumulation, GT kernel outputs, numpy copies, encoders); measured on 640x480 frames with
# every pass: ~1.3 KiB per pixel. The limit leaves room for the scene.
BYTES_PER_PIXEL = 1400
MAX_SIDE = 16384


def _fail(message):
    raise argparse.ArgumentTypeError(message)


def int_at_least(low):
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            _fail(f"must be an integer, got '{text}'")
        if value < low:
            _fail(f"must be at least {low}, got {value}")
        return value

    parse.__name__ = f"integer >= {low}"
    return parse


def port(text):
    """A TCP port, 0 (any free one) to 65535."""
    value = int_at_least(0)(text)
    if value > 65535:
        _fail(f"must be a TCP port (0-65535), got {value}")
    return value


def spp_value(text):
    """An spp >= 1, or 'auto'."""
    if text.strip().lower() == "auto":
        return "auto"
    return int_at_least(1)(text)


spp_value.__name__ = "integer >= 1 or 'auto'"


def finite_float(low=None, high=None, inclusive=True):
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            _fail(f"must be a number, got '{text}'")
        if not math.isfinite(value):
            _fail(f"must be finite, got '{text}'")
        if low is not None and (value < low if inclusive else value <= low):
            _fail(f"must be {'at least' if inclusive else 'more than'} {low:g}, got {value:g}")
        if high is not None and value > high:
            _fail(f"must be at most {high:g}, got {value:g}")
        return value

    parse.__name__ = "number"
    return parse


def memory_limit_bytes():
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return 16 * 2**30


def resolution(text):
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        _fail(f"resolution must look like 640x480, got '{text}'")
    if w <= 0 or h <= 0:
        _fail(f"resolution must be positive, got {w}x{h}")
    if max(w, h) > MAX_SIDE:
        _fail(f"{w}x{h} exceeds {MAX_SIDE} pixels a side")
    need = w * h * BYTES_PER_PIXEL
    have = memory_limit_bytes()
    if need > 0.8 * have:
        _fail(f"{w}x{h} needs about {need / 2**30:.1f} GiB, more than this machine's {have / 2**30:.1f} GiB allows")
    return w, h


def frame_range(text):
    try:
        a, b = (int(x) for x in text.split(":"))
    except ValueError:
        _fail(f"frames must look like A:B (B exclusive), got '{text}'")
    if a < 0 or b <= a:
        _fail(f"frames A:B need 0 <= A < B, got {a}:{b}")
    return a, b


def scale(text):
    """A uniform factor or sx,sy,sz, each finite and positive."""
    parts = text.split(",")
    if len(parts) not in (1, 3):
        _fail(f"scale is one factor or sx,sy,sz, got '{text}'")
    values = []
    for part in parts:
        try:
            value = float(part)
        except ValueError:
            _fail(f"scale must be numbers, got '{text}'")
        if not math.isfinite(value) or value <= 0:
            _fail(f"scale factors must be positive and finite, got '{text}'")
        values.append(value)
    return values[0] if len(values) == 1 else values


def splits(text):
    """name=lo-hi,... (inclusive scene-id ranges), e.g. train=1-70,val=71-80,test=91-100."""
    out = {}
    for item in text.split(","):
        try:
            name, span = item.split("=")
            lo, hi = (int(x) for x in span.split("-"))
        except ValueError:
            _fail(f"splits look like train=1-70,val=71-80; got '{item}' in '{text}'")
        if name not in ("train", "val", "test") or lo > hi:
            _fail(f"split '{item}': name must be train, val or test and lo <= hi")
        out[name] = (lo, hi)
    return out


def existing_path(text):
    path = Path(text)
    if not path.exists():
        _fail(f"{path} does not exist")
    return path


def sequence_path(text):
    """A manifest file, or a folder holding exactly one manifest."""
    path = Path(text)
    if path.is_dir():
        found = sorted(p for p in path.iterdir() if p.suffix in (".yaml", ".yml", ".json") and p.is_file()
                       and _is_manifest(p))
        if len(found) != 1:
            _fail(f"folder {path} holds {len(found)} sequence manifests; name one"
                  + (f" ({', '.join(p.name for p in found)})" if found else ""))
        return found[0]
    if not path.is_file():
        _fail(f"sequence manifest {path} not found")
    return path


def _is_manifest(path):
    try:
        head = path.read_text(errors="replace")[:4000]
    except OSError:
        return False
    return "hsi-render/sequence-1" in head or ("frames" in head and "name" in head)


SUPPORTED_VARIANTS = ("llvm_ad_rgb", "llvm_ad_spectral", "cuda_ad_rgb", "cuda_ad_spectral")


def variant(text):
    """The variants hsi-render is tested with; scalar ones cast one ray at a time (minutes per
    frame) and are refused; a CUDA variant needs a GPU (checked when it is initialised)."""
    if text not in SUPPORTED_VARIANTS:
        _fail(f"variant must be one of {', '.join(SUPPORTED_VARIANTS)}, got '{text}'")
    return text


class DefaultsShown(argparse.HelpFormatter):
    """--help shows each option's default where it has one and its help does not say it."""

    def _get_help_string(self, action):
        text = action.help or ""
        unset = action.default is None or action.default is False or action.default in ("", argparse.SUPPRESS)
        if "default" in text or unset or not action.option_strings:
            return text
        return text + " (default: %(default)s)"


class OneLineParser(argparse.ArgumentParser):
    """Usage errors as one line (`hsi-render render: error: argument --spp: ...`), exit 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")
