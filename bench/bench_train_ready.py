"""#22: the frame index, the exporters and the loader on a rendered demo (320x240, every
annotation, amodal masks, RGB at 1 spp): frames/s of `index`, `export-hmr` (annotations alone),
`export-bop`, and 8 reader processes reading 1,000 frames (ten passes over the dataset) through
open_dataset as a DataLoader's workers would (>= 100 frames/s)."""
import multiprocessing
import time

from bench.common import demo_sequence, machine, scratch_dir

FRAMES = 100
W, H = 320, 240
READERS = 8
READS = 1000


def _read(args):
    dataset, indices = args
    for i in indices:
        dataset[i]
    return len(indices)


def run():
    from render import RenderSettings, build_index, export_bop, export_hmr, open_dataset, render_sequence

    manifest, _ = demo_sequence(frames=FRAMES)
    out = scratch_dir() / "render"
    t0 = time.perf_counter()
    render_sequence(manifest, out, RenderSettings(width=W, height=H, spp=1, denoise="none", progress=False,
                                                  video=False, passes=("rgb", "depth", "normal", "instance",
                                                                       "semantic", "contact", "part", "alpha",
                                                                       "amodal")))
    render_s = time.perf_counter() - t0
    figures = {"machine": machine(), "frames": FRAMES, "resolution": [W, H], "render_s": render_s}
    t0 = time.perf_counter()
    build_index(out, progress=False)
    figures["index_frames_per_s"] = FRAMES / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    written = export_hmr(out, scratch_dir() / "hmr")
    figures["export_hmr_frames_per_s"] = FRAMES / (time.perf_counter() - t0)
    figures["export_hmr_labels"] = sum(written.values())
    t0 = time.perf_counter()
    export_bop(out, scratch_dir() / "bop")
    figures["export_bop_frames_per_s"] = FRAMES / (time.perf_counter() - t0)
    dataset = open_dataset(out)
    t0 = time.perf_counter()
    for i in range(len(dataset)):
        dataset[i]
    figures["loader_one_process_frames_per_s"] = len(dataset) / (time.perf_counter() - t0)
    order = [i % len(dataset) for i in range(READS)]
    chunks = [(dataset, order[k::READERS]) for k in range(READERS)]
    with multiprocessing.get_context("spawn").Pool(READERS) as pool:
        pool.map(_read, [(dataset, [0])] * READERS)  # started and warm, as a DataLoader's workers
        t0 = time.perf_counter()
        read = sum(pool.map(_read, chunks))
        figures["loader_8_processes_frames_per_s"] = read / (time.perf_counter() - t0)
    figures["loader_fields"] = sorted(dataset[0])
    return figures
