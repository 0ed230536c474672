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


def _sequence_url(site, view, frame=None, channel=None):
    url = (site / "seq" / f"views__{view}" / "index.html").as_uri()
    return url + (f"#frame={frame}&channel={channel}" if frame is not None else "")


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
    assert "frame=15" in page.page.url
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
    page.set_overlays(keypoints=False, hands=False)
    page.wait_shown(t, "rgb")
    bare = page.png("#stage").astype(int)
    page.set_overlays(keypoints=True)
    marked = page.png("#stage").astype(int)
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
