"""#25: `hsi-render view` on a 1,000-frame sequence, measured in Debian's chromium (Playwright):
how long the sequence page takes to show its first frame (target <= 2 s) and how fast it scrubs
(target >= 20 frames/s: the slider moved frame by frame, each step waiting until the new image
is decoded and painted). Also the site's build rate. The demo at 320x240 (RGB 1 spp raw, depth,
normal, ids, contact), WebP at the default quality."""
import shutil
import time

from bench.common import demo_sequence, machine, scratch_dir

FRAMES = 1000
SCRUB_STEPS = 300
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]

SCRUB = """async (steps) => {
  const slider = document.getElementById("slider"), img = document.getElementById("frame");
  const t0 = performance.now();
  for (let i = 1; i <= steps; i++) {
    slider.value = String(i); slider.dispatchEvent(new Event("input"));
    await img.decode();
    await new Promise((r) => requestAnimationFrame(r));
  }
  return (performance.now() - t0) / 1000;
}"""


def run():
    from playwright.sync_api import sync_playwright

    from render import RenderSettings, render_sequence
    from render.view.site import build_site

    manifest, _ = demo_sequence(FRAMES)
    out = scratch_dir() / "render"
    t0 = time.perf_counter()
    render_sequence(manifest, out, RenderSettings(width=320, height=240, spp=1, denoise="none", progress=False,
                                                  video=False, passes=("rgb", "depth", "normal", "instance",
                                                                       "semantic", "part", "contact")))
    render_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    index = build_site(out, progress=False)
    build_s = time.perf_counter() - t0
    page_url = (index.parent / "seq" / "main" / "index.html").as_uri()
    chromium = shutil.which("chromium") or "/usr/bin/chromium"
    opens, scrub = [], []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
        for _ in range(3):  # a fresh page each time (no image cache carried over)
            context = browser.new_context(viewport={"width": 1400, "height": 1000})
            page = context.new_page()
            t0 = time.perf_counter()
            page.goto(page_url)
            page.wait_for_function("window.hsiViewer && window.hsiViewer.state().loaded", polling=10)
            opens.append(time.perf_counter() - t0)
            seconds = page.evaluate(SCRUB, SCRUB_STEPS)
            scrub.append(SCRUB_STEPS / seconds)
            context.close()
        browser.close()
    data_js = (index.parent / "seq" / "main" / "sequence.js").stat().st_size
    return {"benchmark": "viewer", "frames": FRAMES, "resolution": [320, 240], "machine": machine(),
            "render_s": render_s, "site_build_s": build_s, "site_build_frames_per_s": FRAMES / build_s,
            "sequence_js_bytes": data_js, "open_s": opens, "open_s_worst": max(opens),
            "scrub_frames_per_s": scrub, "scrub_frames_per_s_worst": min(scrub)}
