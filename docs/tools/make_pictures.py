"""The docs' pictures that come from a render: one demo frame with its channels
(docs/images/channels.png) and the B.7 camera plan's top-down map (docs/images/camera_plan.png).
Run from the repository root: `python docs/tools/make_pictures.py` (about a minute on 2 cores).
The other pictures (the viewer, the character) come from their tests' screenshots."""
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
FRAME = 60  # the demo's hand on the bottle
TILE = (320, 240)


def _label(image, text):
    draw = ImageDraw.Draw(image)
    draw.rectangle((0, 0, 8 + 7 * len(text), 16), fill=(0, 0, 0))
    draw.text((4, 2), text, fill=(255, 255, 255))
    return image


def channel_tiles(render_dir, frame):
    from render import depth_preview, palette_colours, read_exr

    exr = read_exr(render_dir / "exr" / f"{frame:06d}.exr")
    rgb = Image.open(render_dir / "rgb" / f"{frame:06d}.png").convert("RGB")
    depth = depth_preview(exr["depth.Z"])
    normal = np.stack([exr[f"normal.{c}"] for c in "XYZ"], -1)
    normal = np.where(np.isfinite(normal), (normal * 0.5 + 0.5) * 255, 0).clip(0, 255).astype(np.uint8)
    ids = exr["instance"].astype(np.int64)
    instance = palette_colours(int(ids.max()) + 1)[ids]
    part = palette_colours(int(exr["part"].max()) + 1)[exr["part"].astype(np.int64)]
    contact = np.asarray(rgb, np.float32) * 0.35
    contact[exr["contact"] > 0] = (255, 40, 40)
    return [("RGB (8 spp, denoised)", rgb), ("depth", depth), ("normal (camera axes)", normal),
            ("instance", instance), ("body part", part), ("contact", contact.astype(np.uint8))]


def montage(tiles, columns=3):
    rows = -(-len(tiles) // columns)
    sheet = Image.new("RGB", (columns * TILE[0], rows * TILE[1]))
    for k, (name, tile) in enumerate(tiles):
        image = tile if isinstance(tile, Image.Image) else Image.fromarray(np.asarray(tile, np.uint8))
        sheet.paste(_label(image.resize(TILE, Image.NEAREST), name), ((k % columns) * TILE[0], (k // columns) * TILE[1]))
    return sheet


def main():
    from render import RenderSettings, render_sequence
    from scenes.demo import write_demo_sequence
    from scenes.output_names import CAMERA_PLOTS, PLOTS_DIR

    images = ROOT / "docs" / "images"
    with tempfile.TemporaryDirectory() as tmp:
        manifest = write_demo_sequence(Path(tmp) / "sequence", frames=120)
        out = Path(tmp) / "render"
        settings = RenderSettings(width=TILE[0], height=TILE[1], spp=8, progress=False, video=False,
                                  passes=("rgb", "depth", "normal", "instance", "semantic", "contact", "part"))
        render_sequence(manifest, out, settings, frames=[FRAME])
        montage(channel_tiles(out, FRAME)).save(images / "channels.png", optimize=True)
        shutil.copy(out / PLOTS_DIR / CAMERA_PLOTS["map"], images / "camera_plan.png")
    print(f"wrote {images / 'channels.png'}, {images / 'camera_plan.png'}")


if __name__ == "__main__":
    main()
