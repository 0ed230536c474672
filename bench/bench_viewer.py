"""#25, #34: `hsi-render view` on a 1,000-frame sequence, measured in Debian's chromium
(Playwright): how long the sequence page takes to show its first frame (target <= 2 s), how fast
it scrubs (target >= 20 frames/s: the slider moved frame by frame, each step waiting until the
new image is decoded and painted), and the hover readout (#34, target <= 16 ms: a mousemove
handled and its readout written, over 200 pixels; and how long a frame's readout data takes to
arrive after the player stops on it). Also the site's build rate and size. The demo at 320x240
(RGB 1 spp raw, depth, normal, ids, contact), WebP at the default quality."""
import shutil
import time

from bench.common import demo_sequence, machine, scratch_dir

FRAMES = 1000
SCRUB_STEPS = 300
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]

HOVER = """(count) => {
  const v = document.getElementById("viewport"), rect = v.getBoundingClientRect();
  const times = [];
  for (let i = 0; i < count; i++) {
    const x = rect.left + 5 + ((i * 7919) % (rect.width - 10)), y = rect.top + 5 + ((i * 104729) % (rect.height - 10));
    const t0 = performance.now();
    v.dispatchEvent(new MouseEvent("mousemove", { clientX: x, clientY: y, bubbles: true }));
    const text = document.getElementById("readout").textContent;
    times.push(performance.now() - t0);
    if (!text.includes("depth")) return null;
  }
  times.sort((a, b) => a - b);
  return { median_ms: times[Math.floor(count / 2)], p99_ms: times[Math.floor(count * 0.99)], max_ms: times[count - 1] };
}"""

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
    opens, scrub, hover, probe_wait = [], [], [], []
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
            t0 = time.perf_counter()
            page.evaluate("window.hsiViewer.show(500)")
            page.wait_for_function("window.hsiViewer.probeLoaded()", polling=5)
            probe_wait.append(time.perf_counter() - t0)
            hover.append(page.evaluate(HOVER, 200))
            context.close()
        browser.close()
    data_js = (index.parent / "seq" / "main" / "sequence.js").stat().st_size
    probe_bytes = sum(p.stat().st_size for p in (index.parent / "seq" / "main" / "probe").iterdir())
    exr_bytes = sum(p.stat().st_size for p in (out / "exr").iterdir())
    return {"benchmark": "viewer", "frames": FRAMES, "resolution": [320, 240], "machine": machine(),
            "render_s": render_s, "site_build_s": build_s, "site_build_frames_per_s": FRAMES / build_s,
            "sequence_js_bytes": data_js, "open_s": opens, "open_s_worst": max(opens),
            "scrub_frames_per_s": scrub, "scrub_frames_per_s_worst": min(scrub),
            "hover_readout": hover, "hover_readout_ms_worst_p99": max(h["p99_ms"] for h in hover),
            "readout_data_arrives_s": probe_wait, "readout_bytes_per_frame": probe_bytes / FRAMES,
            "exr_bytes_per_frame": exr_bytes / FRAMES}
