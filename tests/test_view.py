"""`hsi-render view` in a real browser: Debian's chromium driven by Playwright, on a multi-view
render of the demo. The pages load without console errors (from file:// and over --serve); the
slider shows the frame it is moved to (the screenshot equals the encoded image); the instance
channel shows each label's colour where the EXR has its id; keypoints land on keypoints.npz;
the dataset page's filter finds what it should."""
import contextlib
import io
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from render import read_exr

CHROMIUM = os.environ.get("HSI_CHROMIUM", shutil.which("chromium") or "/usr/bin/chromium")
pytestmark = pytest.mark.skipif(not Path(CHROMIUM).is_file(), reason=f"no chromium at {CHROMIUM} (./hsi test installs it)")
W, H = 240, 180
FRAMES = 8
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run", "--force-color-profile=srgb"]


@pytest.fixture(scope="module")
def rendered(demo_manifest, tmp_path_factory):
    """The demo seen by two views (the planner's, and its stereo partner), every channel the viewer shows."""
    import yaml

    from render import RenderSettings, render_sequence

    folder = tmp_path_factory.mktemp("view")
    data = yaml.safe_load(demo_manifest.read_text())
    data["views"] = [{"name": "left"}, {"name": "right", "type": "stereo", "of": "left"}]
    manifest = demo_manifest.parent / "two_views.yaml"
    manifest.write_text(yaml.safe_dump(data))
    out = folder / "render"
    render_sequence(manifest, out, RenderSettings(
        width=W, height=H, spp=2, denoise="none", progress=False, video=False,
        passes=("rgb", "depth", "normal", "instance", "semantic", "part", "contact", "flow", "amodal")),
        frames=range(10, 10 + FRAMES))
    return out


@pytest.fixture(scope="module")
def site(rendered):
    from render.view.site import build_site

    return build_site(rendered, fmt="png", progress=False).parent  # lossless: screenshots compare exactly


@pytest.fixture(scope="module")
def browser():
    playwright = pytest.importorskip("playwright.sync_api")
    with playwright.sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield chromium
        chromium.close()


class Page:
    """A page with its console errors collected."""

    def __init__(self, browser, url):
        self.page = browser.new_page(viewport={"width": 1400, "height": 1000})
        self.errors = []
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.goto(url)

    def state(self):
        return self.page.evaluate("window.hsiViewer.state()")

    def wait_shown(self, frame, channel):
        self.page.wait_for_function(
            "([f, c]) => { const s = window.hsiViewer.state(); return s.frame === f && s.channel === c && s.loaded; }",
            arg=[frame, channel])

    def png(self, selector):
        """The element's pixels on screen (what is drawn over it included)."""
        from PIL import Image

        box = self.page.locator(selector).bounding_box()
        clip = {"x": round(box["x"]), "y": round(box["y"]), "width": round(box["width"]), "height": round(box["height"])}
        return np.asarray(Image.open(io.BytesIO(self.page.screenshot(clip=clip))).convert("RGB"))

    def set_overlays(self, **on):
        for name, checked in on.items():
            self.page.locator(f"#overlays input[data-overlay={name}]").set_checked(checked)


def _sequence_url(site, view, frame=None, channel=None, zoom=1):
    """The page at one site pixel per screen pixel (zoom=1; None: fitted to the window)."""
    url = (site / "seq" / f"views__{view}" / "index.html").as_uri()
    url += f"#frame={frame}&channel={channel}" if frame is not None else "#"
    return url + (f"&zoom={zoom}" if zoom is not None else "")


def test_pages_load_without_console_errors_and_show_every_channel(site, browser):
    page = Page(browser, (site / "index.html").as_uri())
    assert page.page.locator("#sequences tbody tr").count() == 2
    page.page.locator("#sequences a", has_text="right").click()
    page.page.wait_for_function("window.hsiViewer && window.hsiViewer.state().loaded")
    data = json.loads(re.search(r"= (.*);\s*$", (site / "seq" / "views__right" / "sequence.js").read_text(), re.S)[1])
    assert set(data["channels"]) == {"rgb", "depth", "normal", "instance", "semantic", "part", "contact", "flow", "amodal"}
    for channel in data["channels"]:
        page.page.locator(f"#channels button[data-channel={channel}]").click()
        page.wait_shown(10, channel)
    page.page.keyboard.press("Space")  # play at the sequence's fps, then stop
    page.page.wait_for_function("window.hsiViewer.state().frame > 11")
    page.page.keyboard.press("Space")
    assert page.errors == []


def test_the_slider_shows_the_frame_it_is_moved_to(site, rendered, browser):
    from PIL import Image

    page = Page(browser, _sequence_url(site, "left"))
    page.set_overlays(keypoints=False, hands=False)
    index = 5  # frame 15
    page.page.eval_on_selector("#slider", "(el, v) => { el.value = v; el.dispatchEvent(new Event('input')); }", index)
    page.wait_shown(15, "rgb")
    page.page.wait_for_function("location.hash.includes('frame=15&')")  # the address, once the player rests
    shown = page.png("#frame")
    encoded = np.asarray(Image.open(site / "seq" / "views__left" / "rgb" / "000015.png").convert("RGB"))
    np.testing.assert_array_equal(shown, encoded)
    np.testing.assert_array_equal(encoded, np.asarray(Image.open(rendered / "views" / "left" / "rgb" / "000015.png")))
    page.page.keyboard.press("ArrowRight")
    page.wait_shown(16, "rgb")
    assert page.errors == []


def test_the_instance_channel_shows_each_labels_colour_where_the_exr_has_its_id(site, rendered, browser):
    page = Page(browser, _sequence_url(site, "left", 13, "instance"))
    page.set_overlays(keypoints=False, hands=False)
    page.wait_shown(13, "instance")
    shown = page.png("#frame")
    ids = read_exr(rendered / "views" / "left" / "exr" / "000013.exr")["instance"]
    swatches = page.page.eval_on_selector_all(
        "#labels tbody tr", "rows => rows.map(r => [Number(r.dataset.id), r.querySelector('.swatch').style.background])")
    colours = {i: tuple(int(c) for c in re.findall(r"\d+", css)) for i, css in swatches}
    present = [int(i) for i in np.unique(ids) if i > 0]
    assert len(present) >= 4
    for iid in present:
        assert (shown[ids == iid] == colours[iid]).all(), iid
    assert page.errors == []


def test_the_keypoint_overlay_lands_on_keypoints_npz(site, rendered, browser):
    """The overlay drawn alone (the difference of two screenshots): each isolated joint's mark
    is centred within 1 px of its 2-D keypoint."""
    from scipy import ndimage

    t = 12
    page = Page(browser, _sequence_url(site, "left", t, "rgb"))
    page.set_overlays(keypoints=False, hands=False, skeleton=False)
    page.wait_shown(t, "rgb")
    bare = page.png("#frame").astype(int)
    page.set_overlays(keypoints=True)
    marked = page.png("#frame").astype(int)
    drawn = np.abs(marked - bare).sum(-1) > 30
    kp = np.load(rendered / "views" / "left" / "annotations" / "keypoints.npz")
    row = int(np.flatnonzero(kp["frames"] == t)[0])
    xy, vis = kp["joints_2d"][row], kp["visibility"][row]
    shown = xy[vis > 0]
    labels, count = ndimage.label(drawn)
    centres = np.array(ndimage.center_of_mass(drawn, labels, range(1, count + 1)))[:, ::-1]  # (x, y) pixel indices
    isolated = [p for p in shown if np.sort(np.linalg.norm(shown - p, axis=1))[1] > 9]
    assert len(isolated) >= 3
    for p in isolated:
        nearest = np.linalg.norm(centres - p, axis=1).min()
        assert nearest <= 1.0, (p, nearest)
    assert page.errors == []


def test_the_dataset_filter_finds_what_it_should(site, browser):
    page = Page(browser, (site / "index.html").as_uri())
    rows = lambda: page.page.eval_on_selector_all("#sequences tbody tr", "rs => rs.map(r => r.dataset.key)")  # noqa: E731
    assert rows() == ["views__left", "views__right"]
    data = json.loads(re.search(r"= (.*);\s*$", (site / "dataset.js").read_text(), re.S)[1])["sequences"]
    seen = next(r["classes"] for r in data if r["key"] == "views__left")[-1]  # a class visible in the left view
    for text, expected in [("right", ["views__right"]), ("split:none", ["views__left", "views__right"]),
                           ("frames>100", []), (f"frames={FRAMES}", ["views__left", "views__right"]),
                           (f"{seen} left", ["views__left"]), ("contact>0", ["views__left", "views__right"])]:
        page.page.fill("#filter", text)
        assert rows() == expected, text
    page.page.fill("#filter", "")
    by_hands = [r["key"] for r in sorted(data, key=lambda r: r["hand_visibility"])]
    assert by_hands[0] != by_hands[1] or len({r["hand_visibility"] for r in data}) == 1
    page.page.locator("#sequences th[data-key=hand_visibility]").click()
    assert rows() == by_hands
    page.page.locator("#sequences th[data-key=hand_visibility]").click()  # again: descending
    assert rows() == by_hands[::-1]
    assert page.errors == []


def test_dataset_rows_come_from_the_index_when_it_is_there(site, rendered):
    from render.output.index import build_index
    from render.view.site import build_site

    before = json.loads(re.search(r"= (.*);\s*$", (site / "dataset.js").read_text(), re.S)[1])["sequences"]
    build_index(rendered, progress=False)
    other = build_site(rendered, rendered.parent / "site_from_index", fmt="webp", progress=False).parent
    after = json.loads(re.search(r"= (.*);\s*$", (other / "dataset.js").read_text(), re.S)[1])["sequences"]
    assert [r["source"] for r in before] == ["outputs"] * 2 and [r["source"] for r in after] == ["index.parquet"] * 2
    for a, b in zip(before, after):
        for key in ("frames", "contact_frames", "hand_visibility", "classes"):  # one definition of each
            assert a[key] == b[key], key
    labelled = {v["class"] for v in json.loads((rendered / "labels.json").read_text())["instances"].values()}
    assert set(before[0]["classes"]) < labelled  # the classes seen in the frames, not every labelled one
    (rendered / "index.parquet").unlink()


@contextlib.contextmanager
def _serving(site, rendered):
    """`hsi-render view --serve 0` in a subprocess: yields (its port, the process); stopped by
    SIGTERM on the way out (its stderr then in proc.stderr_text)."""
    proc = subprocess.Popen([sys.executable, "-m", "render.cli", "view", str(rendered), "--out", str(site),
                             "--format", "png", "--serve", "0", "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        while True:
            line = proc.stdout.readline()
            assert line, proc.stderr.read()
            match = re.search(r"http://127\.0\.0\.1:(\d+)/", line)
            if match:
                break
        yield int(match[1]), proc
    finally:
        proc.terminate()
        _, proc.stderr_text = proc.communicate(timeout=20)


def test_serve_answers_over_http_and_stops(site, rendered, browser):
    """--serve PORT: the same pages over HTTP; the server stops on SIGTERM, nothing left behind."""
    with _serving(site, rendered) as (port, proc):
        page = Page(browser, f"http://127.0.0.1:{port}/seq/views__left/index.html#frame=14&channel=depth")
        page.wait_shown(14, "depth")
        assert page.errors == []
    assert proc.returncode is not None


def test_failed_sequences_are_listed_and_found(rendered, browser, tmp_path):
    """A batch's failures.json: a sequence that failed before writing anything gets a row of
    its own (no link); failures of a rendered one are shown on its rows; `failures>0` finds both."""
    from render.output.layout import BatchFiles
    from render.view.site import build_site

    failures = BatchFiles(rendered).failures  # where a batch writes it
    failures.write_text(json.dumps([
        {"unit": {"name": "ghost", "kind": "prepare", "start": 0}, "error": "file x.obj: not found", "traceback": ""},
        {"unit": {"name": "demo", "kind": "chunk", "start": 30}, "error": "frame 31: NaN in poses", "traceback": ""}]))
    try:
        site = build_site(rendered, tmp_path / "site", fmt="webp", progress=False).parent
    finally:
        failures.unlink()
    page = Page(browser, (site / "index.html").as_uri() + "#filter=failures%3E0")
    keys = page.page.eval_on_selector_all("#sequences tbody tr", "rs => rs.map(r => [r.dataset.key, r.className])")
    assert sorted(k for k, _ in keys) == ["ghost", "views__left", "views__right"]
    assert all(c == "failed" for _, c in keys)
    assert page.page.locator("#sequences tbody tr[data-key=ghost] a").count() == 0
    assert "NaN in poses" in page.page.locator("#sequences tbody tr[data-key=views__left]").inner_text()
    assert page.errors == []


def test_a_damaged_output_is_said_to_be_damaged(rendered, browser, tmp_path, caplog):
    """Deleted EXRs, RGB PNGs, camera_plan.json and contact.npz: `view` warns of each, the page
    lists them and marks what it cannot show (the frame whose RGB is gone, the plan that is
    missing rather than "fixed camera", contact frames unknown rather than 0)."""
    import logging

    from render.view.site import build_site

    damaged = tmp_path / "render"
    shutil.copytree(rendered, damaged)
    left = damaged / "views" / "left"
    (left / "exr" / "000012.exr").unlink()
    (left / "rgb" / "000013.png").unlink()
    (damaged / "camera_plan.json").unlink()
    (damaged / "annotations" / "contact.npz").unlink()
    with caplog.at_level(logging.WARNING, logger="hsi-render.view"):
        site = build_site(damaged, tmp_path / "site", fmt="png", progress=False).parent
    said = [r.getMessage() for r in caplog.records if "views/left" in r.getMessage()]
    for needle in ("exr/: 1 frame(s) missing (12)", "rgb/: the RGB PNG of 1 frame(s) missing (13)",
                   "camera_plan.json missing", "contact.npz missing"):
        assert any(needle in line for line in said), (needle, said)
    page = Page(browser, _sequence_url(site, "left", 13, "rgb"))
    page.page.wait_for_function("() => window.hsiViewer.state().missing")
    assert page.page.locator("#missing").is_visible()
    listed = page.page.locator("#missing li").all_inner_texts()
    assert len(listed) == 4 and any("camera_plan.json" in line for line in listed)
    assert "rgb missing" in page.page.locator("#frame-label").inner_text()
    assert page.page.evaluate("HSI_SEQUENCE.plan_missing") and 12 not in page.page.evaluate("HSI_SEQUENCE.frames")
    page.page.evaluate("window.hsiViewer.show(0)")
    assert not page.state()["missing"]
    rows = json.loads(re.search(r"= (.*);\s*$", (site / "dataset.js").read_text(), re.S)[1])["sequences"]
    assert all(r["contact_frames"] is None and r["missing"] for r in rows)
    assert page.errors == []


def test_serve_answers_a_nul_byte_with_400_not_a_traceback(site, rendered):
    """`%00` in a request: 400, and nothing on the server's stderr."""
    import http.client

    with _serving(site, rendered) as (port, proc):
        connection = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        connection.request("GET", "/seq/%00/index.html")
        assert connection.getresponse().status == 400
        connection.close()
    assert "Traceback" not in proc.stderr_text, proc.stderr_text


# ---- the inspection tools -------------------------------------------------------------------

def _hover(page, x, y):
    """Move the mouse over render pixel (x, y) and wait for its readout."""
    point = page.page.evaluate("([x, y]) => window.hsiViewer.screenOf(x, y)", [x, y])
    page.page.mouse.move(point["x"], point["y"])
    page.page.wait_for_function("window.hsiViewer.readout() !== null")
    return page.page.evaluate("window.hsiViewer.readout()")


def test_the_hover_readout_is_the_exrs_depth_instance_and_part(site, rendered, browser):
    """At 16 pixels (the person, objects, walls, a miss), fitted to the window: the readout's
    depth, instance and part equal the EXR's (float32 depth exactly), and its text names them;
    a click pins one."""
    t = 13
    page = Page(browser, _sequence_url(site, "left", t, "rgb", zoom=None))
    page.wait_shown(t, "rgb")
    page.page.wait_for_function(f"window.hsiViewer.probeLoaded({t})")
    exr = read_exr(rendered / "views" / "left" / "exr" / f"{t:06d}.exr")
    labels = json.loads((rendered / "labels.json").read_text())["instances"]
    rng = np.random.default_rng(0)
    human = np.argwhere(exr["part"] > 0)
    picks = [tuple(human[i][::-1]) for i in rng.choice(len(human), 6, replace=False)] + \
        [(int(rng.integers(W)), int(rng.integers(H))) for _ in range(10)]
    for x, y in picks:
        value = _hover(page, int(x), int(y))
        assert (value["x"], value["y"]) == (x, y)
        depth = exr["depth.Z"][y, x]
        assert (value["depth"] == float(depth)) if np.isfinite(depth) else value["depth"] in (None, float("inf"))
        assert value["instance"] == int(exr["instance"][y, x]) and value["part"] == int(exr["part"][y, x])
        text = page.page.evaluate("window.hsiViewer.readoutText()")
        iid = int(exr["instance"][y, x])
        assert f"pixel ({x}, {y})" in text and (iid == 0 or labels[str(iid)]["name"] in text)
    page.page.mouse.click(*page.page.evaluate("([x, y]) => { const p = window.hsiViewer.screenOf(x, y); return [p.x, p.y]; }",
                                               [int(picks[0][0]), int(picks[0][1])]))
    assert page.page.locator("#pinned").is_visible() and f"pixel ({picks[0][0]}, {picks[0][1]})" in \
        page.page.locator("#pinned").text_content()
    assert page.errors == []


def test_zoom_x4_shows_each_pixel_as_a_block_of_its_colour(site, browser):
    """Zoomed 4x about a pixel: the 4x4 screen block of that pixel (and its neighbours) has the
    encoded image's colour, crisp (no smoothing)."""
    from PIL import Image

    t, (x, y) = 13, (100, 70)
    page = Page(browser, _sequence_url(site, "left", t, "rgb"))
    page.set_overlays(keypoints=False, hands=False, skeleton=False)
    page.wait_shown(t, "rgb")
    page.page.evaluate("([x, y]) => window.hsiViewer.zoomAround(x, y, 4)", [x, y])
    assert page.state()["scale"] == pytest.approx(4.0)
    encoded = np.asarray(Image.open(site / "seq" / "views__left" / "rgb" / f"{t:06d}.png").convert("RGB"))
    shot = page.png("#viewport")
    box = page.page.locator("#viewport").bounding_box()
    for dx, dy in [(0, 0), (1, 0), (0, 1), (-1, -1), (3, 2)]:
        centre = page.page.evaluate("([x, y]) => window.hsiViewer.screenOf(x, y)", [x + dx, y + dy])
        cx, cy = int(round(centre["x"] - box["x"] - 0.5)), int(round(centre["y"] - box["y"] - 0.5))
        block = shot[cy - 1:cy + 2, cx - 1:cx + 2].reshape(-1, 3)  # the 4x4 block's inner pixels
        assert (block == encoded[y + dy, x + dx]).all(), (dx, dy, block[:3], encoded[y + dy, x + dx])
    assert page.errors == []


def test_blend_at_half_opacity_is_the_average_of_the_two_images(site, browser):
    from PIL import Image

    t = 14
    page = Page(browser, _sequence_url(site, "left", t, "rgb"))
    page.set_overlays(keypoints=False, hands=False, skeleton=False)
    page.page.evaluate("window.hsiViewer.setMode('blend', 'depth', 0.5)")
    page.page.evaluate("window.hsiViewer.setView(1, 0, 0)")
    page.wait_shown(t, "rgb")
    shown = page.png("#frame").astype(int)
    a = np.asarray(Image.open(site / "seq" / "views__left" / "rgb" / f"{t:06d}.png").convert("RGB")).astype(int)
    b = np.asarray(Image.open(site / "seq" / "views__left" / "depth" / f"{t:06d}.png").convert("RGB")).astype(int)
    assert np.abs(shown - (a + b) / 2).max() <= 1.5
    page.page.evaluate("window.hsiViewer.setMode('side', 'instance')")
    page.wait_shown(t, "rgb")
    assert page.page.locator("#second").is_visible()
    assert page.errors == []


def test_every_channel_has_a_legend_and_every_overlay_draws_without_errors(site, browser):
    page = Page(browser, _sequence_url(site, "left", 12, "rgb", zoom=None))
    page.wait_shown(12, "rgb")
    page.set_overlays(keypoints=True, skeleton=True, boxes=True, structure=True, contact=True, hands=True)
    channels = page.page.eval_on_selector_all("#channels button", "bs => bs.map(b => b.dataset.channel)")
    for channel in channels:
        page.page.locator(f"#channels button[data-channel={channel}]").click()
        page.wait_shown(12, channel)
        legend = page.page.locator(f"#legend [data-legend={channel}]")
        assert legend.count() == 1 and legend.text_content().strip(), channel
    page.page.locator("#channels button[data-channel=depth]").click()
    assert "planar depth, m" in page.page.locator("#legend").text_content()
    for key in ("+", "+", "-", "0"):
        page.page.keyboard.press(key)
    assert page.errors == []


def test_the_timeline_marks_the_contact_frames_and_a_click_seeks(site, rendered, browser):
    """Each contact row of the strip is marked on exactly the frames contact.npz says the
    instance is touched (read from the screenshot of the strip); clicking a frame shows it."""
    page = Page(browser, _sequence_url(site, "left", 10, "rgb"))
    page.wait_shown(10, "rgb")
    strip = page.page.evaluate("window.hsiViewer.timeline()")
    contact = np.load(rendered / "annotations" / "contact.npz")
    rows = [r for r in strip["rows"] if r["kind"] == "contact"]
    assert rows
    shot = page.png("#strip")
    scale = shot.shape[1] / strip["width"]
    for r in rows:
        touched = {int(t) for t, row in zip(contact["frames"], contact["contact_instance"]) if (row == r["id"]).any()}
        touched &= set(strip["frames"])
        for i, t in enumerate(strip["frames"]):
            x = strip["label"] + (strip["width"] - strip["label"]) * (i + 0.5) / len(strip["frames"])
            pixel = shot[int((r["y"] + r["h"] / 2) * scale), int(x * scale)]
            marked = not (pixel >= 250).all()
            assert marked == (t in touched) or abs(x - (strip["label"] + (strip["width"] - strip["label"]) *
                                                         (strip["frames"].index(10) + 0.5) / len(strip["frames"]))) < 2, (r, t)
    target = strip["frames"][5]
    box = page.page.locator("#strip").bounding_box()
    x = (strip["label"] + (strip["width"] - strip["label"]) * 5.5 / len(strip["frames"])) * box["width"] / strip["width"]
    page.page.mouse.click(box["x"] + x, box["y"] + 3)
    page.wait_shown(target, "rgb")
    assert page.errors == []


def test_the_dataset_page_shows_thumbnails_totals_and_a_querys_playlist(site, rendered, browser):
    page = Page(browser, (site / "index.html").as_uri())
    page.page.wait_for_function("[...document.querySelectorAll('img.thumb')].every(i => i.complete && i.naturalWidth > 0)")
    assert page.page.locator("img.thumb").count() == 2
    assert f"{2 * FRAMES} frames" in page.page.locator("#totals").text_content()
    labels = json.loads((rendered / "labels.json").read_text())["instances"]
    contact = np.load(rendered / "annotations" / "contact.npz")
    touched = {labels[str(i)]["class"]: set() for row in contact["contact_instance"] for i in np.unique(row) if i >= 0}
    for t, row in zip(contact["frames"], contact["contact_instance"]):
        for i in np.unique(row):
            if i >= 0:
                touched[labels[str(i)]["class"]].add(int(t))
    cls = next(c for c, frames in touched.items() if 0 < len(frames) < FRAMES)  # touched on some frames only
    page.page.fill("#filter", f"contact:{cls} left")
    link = page.page.locator("#sequences a.playlist")
    assert link.count() == 1
    assert [int(f) for f in link.get_attribute("data-frames").split(",")] == sorted(touched[cls])
    link.click()
    page.page.wait_for_function("window.hsiViewer && window.hsiViewer.state().loaded")
    state = page.state()
    assert state["playlist"] == sorted(touched[cls]) and state["frame"] == min(touched[cls])
    page.page.keyboard.press("ArrowRight")
    assert page.state()["frame"] == sorted(touched[cls])[1 % len(touched[cls])]
    assert page.errors == []


def test_export_rerun_reads_back_with_reruns_own_reader(rendered, tmp_path):
    """The recording, read with rerun.chunk.RrdReader: entity paths, the frame and time
    timelines at the sequence's fps, depth and instance images equal to the EXR's, keypoints
    to keypoints.npz, the camera to camera.json, the body mesh to the posed body."""
    import rerun as rr

    from camera.pinhole import load_cameras
    from render.export.rerun import export_rerun
    from render.output.dataset import RenderedSequence
    from scenes.assembler import SceneAssembler

    folder = rendered / "views" / "left"
    result = export_rerun(folder, tmp_path / "left.rrd", progress=False)
    seq = RenderedSequence(folder)
    person = seq.people[0][1]
    for path in ("world/camera", "world/camera/rgb", "world/camera/depth", "world/camera/instance",
                 "world/camera/semantic", "world/camera/part", f"world/camera/keypoints/{person}",
                 f"world/people/{person}/body", "world/objects/bottle"):
        assert path in result["entities"], path
    rows = {}
    for chunk in rr.chunk.RrdReader(tmp_path / "left.rrd").stream().to_chunks():
        batch = chunk.to_record_batch()
        for i in range(batch.num_rows):
            row = {name: batch.column(name)[i].as_py() for name in batch.schema.names
                   if name not in ("log_time", "time", "rerun.controls.RowId")}
            if "time" in batch.schema.names:
                row["time_ns"] = batch.column("time")[i].value  # nanoseconds: pyarrow's as_py stops at microseconds
            rows.setdefault(chunk.entity_path, []).append(row)
    fps = seq.meta["fps"]
    depth_rows = {r["frame"]: r for r in rows["/world/camera/depth"] if r.get("DepthImage:buffer")}
    assert sorted(depth_rows) == seq.frames
    cams, frames = load_cameras(folder / "camera.json")
    cameras = dict(zip(frames, cams))
    kp = seq.annotation("keypoints")
    assembler = SceneAssembler(seq.source_sequence())
    for t in (seq.frames[0], seq.frames[-1]):
        row = depth_rows[t]
        assert row["time_ns"] == pytest.approx(t / fps * 1e9, abs=1)
        exr = read_exr(folder / "exr" / f"{t:06d}.exr")
        depth = np.frombuffer(bytes(row["DepthImage:buffer"][0]), np.float32).reshape(H, W)
        np.testing.assert_array_equal(depth, np.where(np.isfinite(exr["depth.Z"]), exr["depth.Z"], 0))
        ids = next(r for r in rows["/world/camera/instance"] if r.get("frame") == t and r.get("SegmentationImage:buffer"))
        np.testing.assert_array_equal(np.frombuffer(bytes(ids["SegmentationImage:buffer"][0]), np.uint16).reshape(H, W),
                                      exr["instance"])
        points = next(r for r in rows[f"/world/camera/keypoints/{person}"] if r.get("frame") == t)
        visibility = kp["visibility"][seq.row_of("keypoints", t)]
        shown = visibility > 0
        # Rerun's image space: pixel centres at +0.5 (OpenCV's at integers)
        np.testing.assert_allclose(np.array(points["Points2D:positions"]),
                                   kp["joints_2d"][seq.row_of("keypoints", t)][shown] + 0.5, atol=1e-5)
        colours = np.array(points["Points2D:colors"], np.uint32)
        assert len(set(colours[visibility[shown] == 2])) <= 1 and set(colours[visibility[shown] == 2]).isdisjoint(
            colours[visibility[shown] == 1])  # occluded joints coloured apart from visible ones
        camera = next(r for r in rows["/world/camera"] if r.get("frame") == t and r.get("Pinhole:image_from_camera"))
        K = np.array(camera["Pinhole:image_from_camera"][0]).reshape(3, 3).T  # Rerun stores it column-major
        np.testing.assert_allclose(K, cameras[t].K + [[0, 0, 0.5], [0, 0, 0.5], [0, 0, 0]], atol=1e-9)
        pose = next(r for r in rows["/world/camera"] if r.get("frame") == t and r.get("Transform3D:translation"))
        np.testing.assert_allclose(np.array(pose["Transform3D:translation"][0]), cameras[t].center, atol=1e-5)
        body = next(r for r in rows[f"/world/people/{person}/body"] if r.get("frame") == t)
        assert not body.get("Mesh3D:triangle_indices")  # the faces are static, logged once
        posed = assembler.people[0].body(t).vertices
        np.testing.assert_allclose(np.array(body["Mesh3D:vertex_positions"]), posed, atol=1e-6)
        # back-projection with the logged K in Rerun's convention (pixel (u, v) centred at u + 0.5)
        # lands on the posed body: the former OpenCV K put it 1.4 mm (median) off
        import trimesh

        on_body = (exr["part"] > 0) & np.isfinite(exr["depth.Z"])
        v, u = np.nonzero(on_body)
        z = exr["depth.Z"][v, u].astype(np.float64)
        rays = np.linalg.solve(K, np.stack([u + 0.5, v + 0.5, np.ones_like(z)]))
        rotation = np.array(pose["Transform3D:mat3x3"][0]).reshape(3, 3).T
        world = (rotation @ (rays * z)).T + cameras[t].center
        mesh = trimesh.Trimesh(posed, assembler.people[0].body_model.faces, process=False)
        _, distance, _ = trimesh.proximity.closest_point(mesh, world)
        assert np.median(distance) <= 1e-4, np.median(distance)
    faces = [r for r in rows[f"/world/people/{person}/body"] if r.get("Mesh3D:triangle_indices")]
    assert len(faces) == 1 and "frame" not in faces[0]
    context = next(r for r in rows["/world/camera/instance"] if r.get("AnnotationContext:context"))
    assert "bottle" in json.dumps(context["AnnotationContext:context"])


def test_export_rerun_from_the_command_line_writes_one_file_or_one_line(rendered, tmp_path):
    ok = subprocess.run([sys.executable, "-m", "render.cli", "export-rerun", str(rendered / "views" / "left"),
                         "--out", str(tmp_path / "left.rrd"), "--quiet"], capture_output=True, text=True, timeout=600)
    assert ok.returncode == 0, ok.stderr[-2000:]
    assert (tmp_path / "left.rrd").is_file() and "rerun " in ok.stdout
    both = subprocess.run([sys.executable, "-m", "render.cli", "export-rerun", str(rendered), "--out",
                           str(tmp_path / "both.rrd"), "--quiet"], capture_output=True, text=True, timeout=600)
    assert both.returncode == 2 and len(both.stderr.strip().splitlines()) == 1 and "2 sequence folders" in both.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["left.rrd"]  # nothing half-written


def test_a_mouse_drag_that_starts_on_the_image_pans_and_stops_on_release(site, browser):
    """A real mouse drag (down on the image, moves, up): the view pans by the drag; after the
    release moving the mouse pans nothing (the browser's own image drag once took over)."""
    page = Page(browser, _sequence_url(site, "left", 13, "rgb"))
    page.wait_shown(13, "rgb")
    before = page.page.evaluate("window.hsiViewer.view()")
    start = page.page.evaluate("window.hsiViewer.screenOf(120, 90)")
    mouse = page.page.mouse
    mouse.move(start["x"], start["y"])
    mouse.down()
    for k in range(1, 11):
        mouse.move(start["x"] + 8 * k, start["y"] + 5 * k)
    mouse.up()
    after = page.page.evaluate("window.hsiViewer.view()")
    assert (after["tx"] - before["tx"], after["ty"] - before["ty"]) == pytest.approx((80, 50), abs=0.01)
    mouse.move(start["x"] + 200, start["y"] + 150)
    assert page.page.evaluate("window.hsiViewer.view()") == after  # released: nothing follows the mouse
    assert page.state()["frame"] == 13 and page.errors == []


def test_the_readout_names_the_pixel_the_browser_drew_under_the_cursor(site, rendered, browser):
    """At the default fit zoom, every screen column along a row (and every row along a
    column): the readout's pixel is the one whose colour the browser drew at that screen pixel
    (the instance channel, each id its own colour; the screen pixel's centre, not its corner)."""
    from PIL import Image

    t = 13
    page = Page(browser, _sequence_url(site, "left", t, "instance", zoom=None))
    page.set_overlays(keypoints=False, hands=False, skeleton=False)
    page.wait_shown(t, "instance")
    page.page.wait_for_function(f"window.hsiViewer.probeLoaded({t})")
    assert page.state()["scale"] != pytest.approx(round(page.state()["scale"]))  # a fractional zoom
    encoded = np.asarray(Image.open(site / "seq" / "views__left" / "instance" / f"{t:06d}.png").convert("RGB"))
    box = page.page.locator("#viewport").bounding_box()
    shot = page.png("#viewport")
    top = page.page.evaluate("window.hsiViewer.screenOf(0, 0)")
    bottom = page.page.evaluate(f"window.hsiViewer.screenOf({W - 1}, {H - 1})")
    row = int(round((top["y"] + bottom["y"]) / 2))
    column = int(round((top["x"] + bottom["x"]) / 2))
    wrong, checked = [], 0
    points = [(x, row) for x in range(int(top["x"]) + 1, int(bottom["x"]))] + \
        [(column, y) for y in range(int(top["y"]) + 1, int(bottom["y"]))]
    for sx, sy in points:
        page.page.mouse.move(sx, sy)
        value = page.page.evaluate("window.hsiViewer.readout()")
        drawn = shot[int(sy - round(box["y"])), int(sx - round(box["x"]))]
        checked += 1
        if value is None or tuple(encoded[value["y"], value["x"]]) != tuple(drawn):
            wrong.append((sx, sy, value and (value["x"], value["y"])))
    assert checked > 300 and not wrong, wrong[:10]


def test_the_default_sites_id_channels_are_lossless(rendered, tmp_path):
    """The default format (WebP): every instance, semantic and part pixel is exactly its id's
    palette colour (the EXR's ids through the label palette), every contact-touched pixel too."""
    from PIL import Image

    from render.output import writers
    from render.view.site import build_site

    site = build_site(rendered, out=tmp_path / "site", progress=False).parent
    folder = next((site / "seq").glob("views__left"))
    t = 13
    exr = read_exr(rendered / "views" / "left" / "exr" / f"{t:06d}.exr")
    for channel in ("instance", "semantic", "part"):
        path = folder / channel / f"{t:06d}.webp"
        shown = np.asarray(Image.open(path).convert("RGB"))
        expected = writers.id_palette(exr[channel].astype(np.int64))
        assert shown.shape == expected.shape and (shown == expected).all(), channel


def test_readout_text_keys_and_the_frame_box(site, rendered, browser):
    """The depth text parses back to the EXR's float32; the contact-vertex count is contact.npz's;
    Home/End, the frame box and the key help work; a deep link restores zoom and pan; the URL
    changes when the player rests, not on every frame while it plays."""
    t = 13
    page = Page(browser, _sequence_url(site, "left", t, "rgb", zoom=None))
    page.wait_shown(t, "rgb")
    page.page.wait_for_function(f"window.hsiViewer.probeLoaded({t})")
    exr = read_exr(rendered / "views" / "left" / "exr" / f"{t:06d}.exr")
    y, x = np.argwhere(np.isfinite(exr["depth.Z"]) & (exr["part"] > 0))[0]
    _hover(page, int(x), int(y))
    text = page.page.evaluate("window.hsiViewer.readoutText()")
    depth = re.search(r"depth ([0-9.e+-]+) m", text)[1]
    assert np.float32(float(depth)) == exr["depth.Z"][y, x]
    with np.load(rendered / "annotations" / "contact.npz") as c:
        row = list(c["frames"]).index(t)
        expected = int((c["contact_instance"][row] >= 0).sum())
    cells = page.page.eval_on_selector_all("#frame-meta tr", "rs => rs.map(r => r.textContent)")
    assert any(c.startswith("contact vertices") and c.endswith(str(expected)) for c in cells), cells
    page.page.keyboard.press("End")
    assert page.state()["frame"] == 10 + FRAMES - 1
    page.page.keyboard.press("Home")
    assert page.state()["frame"] == 10
    page.page.fill("#frame-box", "12")
    page.page.press("#frame-box", "Enter")
    assert page.state()["frame"] == 12
    page.page.locator("body").click(position={"x": 5, "y": 5})
    page.page.keyboard.press("?")
    assert page.page.locator("#keys").is_visible() and "Home" in page.page.locator("#keys").text_content()
    page.page.evaluate("window.hsiViewer.setView(2.5, -40, -30)")
    page.page.wait_for_function("location.hash.includes('tx=-40.0')")
    linked = Page(browser, page.page.url)
    linked.wait_shown(12, "rgb")
    assert linked.page.evaluate("window.hsiViewer.view()") == {"s": 2.5, "tx": -40, "ty": -30}
    page.page.evaluate("window.hsiViewer.show(0)")
    page.page.wait_for_function("location.hash.startsWith('#frame=10&')")
    page.page.click("#play")
    page.page.wait_for_function("window.hsiViewer.state().frame >= 13")
    assert page.page.evaluate("location.hash").startswith("#frame=10&")  # playing: the address waits
    page.page.click("#play")
    frame = page.state()["frame"]
    page.page.wait_for_function(f"location.hash.startsWith('#frame={frame}&')")
    assert page.errors == [] and linked.errors == []


def test_an_unknown_query_key_is_an_error_not_an_empty_list(site, browser):
    page = Page(browser, (site / "index.html").as_uri())
    page.page.fill("#filter", "contcat>0")
    assert page.page.locator("#query-error").is_visible()
    assert "contcat" in page.page.locator("#query-error").text_content()
    page.page.fill("#filter", "contact>0")
    assert not page.page.locator("#query-error").is_visible()
    assert page.errors == []


def test_the_depth_bar_reads_what_its_ticks_say_and_keeps_its_end_labels(site, browser):
    """Each column of the depth legend's bar, decoded through the previews' own colour map
    (render/output/writers.py), is the depth its tick scale gives that column, to half a colour
    step (the bar once drew the colour for i/63 at i/64: up to 1.6 % of the range, 0.1 m, low);
    every tick is drawn and no label runs off the canvas (the last one was clipped)."""
    from render.output import writers

    page = Page(browser, _sequence_url(site, "left", 12, "depth", zoom=None))
    page.wait_shown(12, "depth")
    bar = page.page.evaluate("""() => { const c = document.getElementById('depth-bar');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height);
        return {width: c.width, height: c.height, data: Array.from(d.data), range: window.HSI_SEQUENCE.depth_range_m}; }""")
    pixels = np.asarray(bar["data"], np.uint8).reshape(bar["height"], bar["width"], 4)
    lo, hi = bar["range"]
    lut = writers._turbo_lut().astype(np.int64)
    left, width = 14, 280  # the bar's place on its canvas (viewer.js depthBar)
    errors = []
    for x in range(width):
        colour = pixels[7, left + x, :3].astype(np.int64)
        j = int(np.argmin(np.abs(lut - colour).sum(1)))
        assert np.abs(lut[j] - colour).sum() == 0, (x, colour)  # a colour of the previews' map
        shown = (j + 0.5) / 255  # the middle of the depths the preview paints this colour
        errors.append(abs(shown - (x + 0.5) / width))
    colour_step = 1 / 63  # the legend's 64 colours (writers.depth_colours)
    assert max(errors) <= colour_step / 2 + 1 / 255, max(errors) * (hi - lo)
    ink = (pixels[..., 3] > 0) & (pixels[..., :3].max(-1) < 100)
    for k in range(5):
        x = min(left + width * k // 4, left + width - 1)
        assert ink[14:18, x].all(), k  # the tick
    labels = np.flatnonzero(ink[19:].any(0))
    assert labels.min() > 0 and labels.max() < bar["width"] - 1  # no label touches an edge: none clipped
    assert labels.max() >= left + width - 10  # the last label is drawn, ending at its tick
    assert page.errors == []


def test_the_contact_legend_names_only_the_frames_own_contacts(site, rendered, browser):
    """On each frame the contact channel's legend lists exactly the instances contact.npz says the
    body touches on that frame, and says there is no contact where there is none (it listed every
    instance touched anywhere in the sequence, on frames with no contact too)."""
    with np.load(rendered / "annotations" / "contact.npz") as c:
        touched = {int(t): {int(i) for i in row if i > 0} for t, row in zip(c["frames"], c["contact_instance"])}
    frames = [t for t in range(10, 10 + FRAMES)]
    everything = set().union(*touched.values())
    assert any(touched[t] for t in frames) and any(touched[t] != everything for t in frames)  # the test can tell
    page = Page(browser, _sequence_url(site, "left", frames[0], "contact", zoom=None))
    for t in frames:
        page.page.evaluate(f"window.hsiViewer.show({frames.index(t)})")
        page.wait_shown(t, "contact")
        legend = page.page.locator("#legend [data-legend=contact]")
        names = legend.locator(".item").all_text_contents()
        assert {int(n.split()[0]) for n in names} == touched[t], (t, names)
        assert ("no contact on this frame" in legend.text_content()) == (not touched[t]), t
    assert page.errors == []


def test_the_rerun_recording_opens_on_the_camera_with_rgb_beside_the_segmentation(rendered, tmp_path):
    """The recording's default blueprint, read back with Rerun's own reader: the viewport's root
    is a set of tabs whose active tab holds, side by side, a 2-D view of the camera showing the
    RGB (with keypoints) and one showing the instance segmentation; the 3-D world is the other tab
    (it opened on a 3-D view from outside the room)."""
    import uuid

    import rerun as rr

    from render.export.rerun import export_rerun

    export_rerun(rendered / "views" / "left", tmp_path / "left.rrd", progress=False)
    reader = rr.chunk.RrdReader(tmp_path / "left.rrd")
    blueprints = reader.blueprints()
    assert len(blueprints) == 1
    entities = {}
    for chunk in reader.stream(store=blueprints[0]).to_chunks():
        batch = chunk.to_record_batch()
        for i in range(batch.num_rows):
            row = {name: batch.column(name)[i].as_py() for name in batch.schema.names if ":" in name}
            entities.setdefault(chunk.entity_path.lstrip("/"), {}).update(
                {k: v for k, v in row.items() if v is not None and ":" in k})
    root = "container/" + str(uuid.UUID(bytes=bytes(entities["viewport"]["ViewportBlueprint:root_container"][0])))
    tabs = entities[root]
    assert tabs["ContainerBlueprint:container_kind"] == [1]  # Tabs
    active = tabs["ContainerBlueprint:active_tab"][0]
    assert active == tabs["ContainerBlueprint:contents"][0]
    camera = entities[active]
    assert camera["ContainerBlueprint:container_kind"] == [2]  # Horizontal: side by side
    views = [entities[v] for v in camera["ContainerBlueprint:contents"]]
    contents = [entities[v + "/ViewContents"]["ViewContents:query"] for v in camera["ContainerBlueprint:contents"]]
    assert [v["ViewBlueprint:class_identifier"] for v in views] == [["2D"], ["2D"]]
    assert all(v["ViewBlueprint:space_origin"] == ["world/camera"] for v in views)
    assert "world/camera/rgb" in contents[0] and "world/camera/instance" in contents[1]
    other = entities[tabs["ContainerBlueprint:contents"][1]]
    assert other["ViewBlueprint:class_identifier"] == ["3D"]
