"""The HTML report in a real browser: Playwright (sync API) drives Debian's headless Chromium, /usr/bin/chromium,
never a browser of its own. The material page loads with no console or script errors and no request leaving the
machine, every image decodes, the corner plot marks the fitted optimum, the index links the material page, and a
copy of the page with a broken image and a failing script is caught. Screenshots are kept as test artifacts, in
$PHONGVAL_TEST_ARTIFACTS when it names a folder, else in the test's tmp_path."""

import base64
import math
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from playwright.sync_api import sync_playwright

from phongval.plots.figure import MAX_FIGURE_WIDTH

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM = "/usr/bin/chromium"  # Debian's package (tools/env.sh installs it); Playwright downloads nothing
# Headless flags for a machine with no network but the package registries: no sandbox (root in a container), no GPU,
# and none of Chromium's own background traffic (component updates, safe browsing, metrics, sync, crash upload)
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--disable-background-networking",
                 "--disable-component-update", "--disable-default-apps", "--disable-extensions", "--disable-sync",
                 "--disable-breakpad", "--disable-domain-reliability", "--disable-client-side-phishing-detection",
                 "--metrics-recording-only", "--no-first-run", "--no-default-browser-check", "--no-pings"]
ARTIFACTS_ENV = "PHONGVAL_TEST_ARTIFACTS"
VIEWPORT = {"width": 1100, "height": 1600}
MIN_SCREENSHOT_BYTES = 20000  # a rendered page of figures and tables; a blank 1100 px PNG is a few kB
MIN_IMAGES = 3  # the material page's figures: strip, angles, corner (report.write_material_report)
CORNER_ALT = "Posterior (corner plot)"  # the corner figure's caption in report.write_material_report
# the interactive viewer's source images (viewer.comparison_html): full-resolution data, not figures
VIEWER_ALTS = ("reference (RGBE)", "Phong (RGBE)", "material mask")
SRGB_TOL = 1  # out of 255: the page's and NumPy's sRGB transfer round differently by at most one step
TRUTH_RGB = (0xCC, 0x33, 0x11)  # the optimum's line colour in report.figure_corner
TRUTH_RGB_TOL = 10  # per channel, out of 255: antialiasing leaves the line's core at the exact colour
# the optimum's two lines in each of the corner plot's panels are about 1.5 px wide over a ~90 px panel: well over a
# thousand pixels in all; a plot without them has none of this colour (its palette is blue and grey)
MIN_TRUTH_PIXELS = 500
# the corner plot is square (report.figure_corner draws 5.12 x 5.12 inches at MAX_FIGURE_WIDTH / 5.12 dpi)
CORNER_ASPECT_TOL = 0.02


@dataclass(frozen=True)
class PageCheck:
    """What a page did in the browser.

    console_errors : console messages of type "error"; script_errors : uncaught exceptions;
    outside_requests : requests to anything but file: and data: URLs (a report is self-contained);
    images : per <img>, (alt, decoded, natural width, natural height), from HTMLImageElement.decode();
    loaded_attr : the page's own data-images-loaded counter ("ok/total"), or None."""
    console_errors: tuple[str, ...]
    script_errors: tuple[str, ...]
    outside_requests: tuple[str, ...]
    images: tuple[tuple[str, bool, int, int], ...]
    loaded_attr: str | None


# decodes every image itself, rather than trusting the page's own counter: img.decode() alone accepts a truncated
# PNG (Chromium shows the rows it has), a full decode of the image's bytes by createImageBitmap does not. The report's
# images are data: URLs, which fetch() reads without any request leaving the page
DECODE_ALL = """async () => Promise.all(Array.from(document.images, async (img) => {
  try {
    await img.decode();
    const bitmap = await createImageBitmap(img);  // decoded again from the element (a file: page may not fetch)
    const same = bitmap.width === img.naturalWidth && bitmap.height === img.naturalHeight;
    return [img.alt, same && img.naturalWidth > 0, img.naturalWidth, img.naturalHeight];
  } catch (e) { return [img.alt, false, img.naturalWidth, img.naturalHeight]; }
}))"""


def artifacts_dir(tmp_path: Path) -> Path:
    folder = Path(os.environ.get(ARTIFACTS_ENV) or tmp_path)
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def inspect_page(browser, url: str, screenshot: Path | None = None) -> PageCheck:
    context = browser.new_context(viewport=VIEWPORT)
    outside, console, script = [], [], []

    def route(r):  # nothing may leave the machine: record and refuse
        outside.append(r.request.url)
        r.abort()

    context.route(re.compile(r"^(?!file:|data:)"), route)
    page = context.new_page()
    page.on("console", lambda m: console.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: script.append(str(e)))
    page.goto(url, wait_until="load")
    images = tuple(tuple(x) for x in page.evaluate(DECODE_ALL))
    loaded = page.get_attribute("body", "data-images-loaded")
    if screenshot is not None:
        page.screenshot(path=str(screenshot), full_page=True)
    context.close()
    return PageCheck(tuple(console), tuple(script), tuple(outside), images, loaded)


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory) -> Path:
    """A small validate run of the bundled rough-plastic sphere, blue_plastic only."""
    tmp = tmp_path_factory.mktemp("browser")
    out = tmp / "rep"
    env = dict(os.environ)  # the session's reference cache (conftest.py)
    r = subprocess.run([sys.executable, "-m", "phongval", "validate",
                        str(ROOT / "reference_scenes" / "roughplastic_sphere_spot.xml"), "--resolution",
                        "64x48", "--spp", "32", "--batches", "4", "--steps", "500", "--material", "blue_plastic",
                        "--out", str(out)], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        yield b
        b.close()


def test_report_renders_in_chromium(report_dir, browser, tmp_path):
    shot = artifacts_dir(tmp_path) / "report_screenshot.png"
    check = inspect_page(browser, (report_dir / "blue_plastic.html").as_uri(), shot)
    assert not check.console_errors and not check.script_errors, (check.console_errors, check.script_errors)
    assert not check.outside_requests, check.outside_requests
    assert len(check.images) >= MIN_IMAGES, check.images
    assert all(ok for _, ok, _, _ in check.images), check.images
    figures = [img for img in check.images if img[0] not in VIEWER_ALTS]
    assert len(figures) >= MIN_IMAGES and all(0 < w <= MAX_FIGURE_WIDTH for _, _, w, _ in figures), check.images
    n = len(check.images)
    assert check.loaded_attr == f"{n}/{n}"  # the page's own counter agrees
    corner = [img for img in check.images if img[0] == CORNER_ALT]
    assert len(corner) == 1, check.images
    _, _, w, h = corner[0]
    assert abs(w / h - 1.0) <= CORNER_ASPECT_TOL, (w, h)
    assert os.path.getsize(shot) > MIN_SCREENSHOT_BYTES
    assert Image.open(shot).size[0] == VIEWPORT["width"]


def test_corner_plot_marks_the_optimum(report_dir):
    # the Markdown page's corner.png is the same figure the HTML page embeds
    png = np.asarray(Image.open(report_dir / "blue_plastic_files" / "corner.png").convert("RGB")).astype(int)
    truth = (np.abs(png - np.array(TRUTH_RGB)).max(axis=-1) <= TRUTH_RGB_TOL).sum()
    assert truth >= MIN_TRUTH_PIXELS, truth


def test_index_links_the_material_page(report_dir, browser, tmp_path):
    context = browser.new_context(viewport=VIEWPORT)
    page = context.new_page()
    page.goto((report_dir / "index.html").as_uri())
    link = page.locator("a[href='blue_plastic.html']").first
    link.click()
    page.wait_for_load_state("load")
    assert page.url.endswith("/blue_plastic.html")
    assert "blue_plastic" in page.title()
    page.screenshot(path=str(artifacts_dir(tmp_path) / "index_to_material.png"))
    context.close()


def test_broken_page_is_caught(report_dir, browser, tmp_path):
    """A copy of the page whose first image is cut to half its bytes, whose second is a PNG signature followed by
    garbage, and with a script that throws: the check must report exactly those two images and the exception."""
    html = (report_dir / "blue_plastic.html").read_text()
    found = list(re.finditer(r"data:image/png;base64,([A-Za-z0-9+/=]+)", html))
    assert len(found) >= MIN_IMAGES
    first = base64.b64decode(found[0].group(1))
    cut = base64.b64encode(first[:len(first) // 2]).decode()
    garbage = base64.b64encode(b"\x89PNG\r\n\x1a\n" + b"not a png" * 64).decode()
    for m, data in sorted(((found[0], cut), (found[1], garbage)), key=lambda x: -x[0].start()):
        html = html[:m.start(1)] + data + html[m.end(1):]  # from the end, so earlier offsets stay valid
    html = html.replace("</body>", "<script>phongval_no_such_function()</script></body>")
    page = tmp_path / "broken.html"
    page.write_text(html)
    shutil.copytree(report_dir / "blue_plastic_files", tmp_path / "blue_plastic_files")  # the linked figures
    check = inspect_page(browser, page.as_uri(), artifacts_dir(tmp_path) / "broken_screenshot.png")
    failed = [alt for alt, ok, _, _ in check.images if not ok]
    assert failed == [check.images[0][0], check.images[1][0]], check.images
    assert any("phongval_no_such_function" in e for e in check.script_errors), check.script_errors


CANVAS_PIXELS = """(sel) => { const c = document.querySelector(sel); const x = c.getContext('2d');
  return Array.from(x.getImageData(0, 0, c.width, c.height).data); }"""


def _viewer_page(browser, report_dir):
    context = browser.new_context(viewport=VIEWPORT)
    page = context.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto((report_dir / "blue_plastic.html").as_uri(), wait_until="load")
    page.wait_for_selector(".pv-viewer[data-ready='1']", timeout=10000)
    return context, page, errors


def _embedded_linear(page, alt: str) -> np.ndarray:
    """The viewer's source image, decoded in NumPy from the page's own data URI (an independent decoder)."""
    import io

    from phongval.report.viewer import rgbe_decode, rgbe_unstack

    src = page.get_attribute(f"img[alt='{alt}']", "src")
    stacked = np.asarray(Image.open(io.BytesIO(base64.b64decode(src.split(",", 1)[1]))).convert("RGB"))
    return rgbe_decode(rgbe_unstack(stacked))


def test_viewer_controls_change_the_displayed_image(report_dir, browser, tmp_path):
    """A scripted click or input changes what the canvas shows, and what it shows is the right image: the reference
    or the Phong fit at the chosen exposure, as NumPy's sRGB transfer of the embedded linear radiance gives it."""
    from phongval.imageio import srgb_encode

    context, page, errors = _viewer_page(browser, report_dir)
    sel = ".pv-viewer canvas"
    h, w = int(page.get_attribute(sel, "height")), int(page.get_attribute(sel, "width"))

    def shown():
        return np.array(page.evaluate(CANVAS_PIXELS, sel), dtype=int).reshape(h, w, 4)[..., :3]

    def expected(alt, ev):
        return np.round(255 * np.clip(srgb_encode(2.0 ** ev * _embedded_linear(page, alt)), 0, 1)).astype(int)

    ev0 = float(page.input_value(".pv-ev"))
    first = shown()
    assert page.get_attribute(sel, "data-mode") == "reference"
    assert np.abs(first - expected("reference (RGBE)", ev0)).max() <= SRGB_TOL
    page.click("button[data-mode='phong']")
    assert page.get_attribute(sel, "data-mode") == "phong"
    phong = shown()
    assert np.abs(phong - expected("Phong (RGBE)", ev0)).max() <= SRGB_TOL and not np.array_equal(phong, first)
    # two stops brighter: the same image at EV + 2
    page.eval_on_selector(".pv-ev", "(e, v) => { e.value = v; e.dispatchEvent(new Event('input')); }", str(ev0 + 2))
    assert np.abs(shown() - expected("Phong (RGBE)", ev0 + 2)).max() <= SRGB_TOL
    assert page.text_content(".pv-ev-out") == f"{ev0 + 2:+.2f} EV"
    page.click("button[data-mode='residual']")
    residual = shown()
    assert page.get_attribute(sel, "data-mode") == "residual" and not np.array_equal(residual, phong)
    page.click("button[data-mode='wipe']")
    page.eval_on_selector(".pv-wipe", "(e) => { e.value = 0.25; e.dispatchEvent(new Event('input')); }")
    wiped = shown()
    cut = math.floor(0.25 * w + 0.5)  # JavaScript's Math.round (half up), not Python's round (half to even)
    left, right = expected("reference (RGBE)", ev0 + 2), expected("Phong (RGBE)", ev0 + 2)
    assert np.abs(wiped[:, :cut] - left[:, :cut]).max() <= SRGB_TOL
    assert np.abs(wiped[:, cut + 1:] - right[:, cut + 1:]).max() <= SRGB_TOL
    page.screenshot(path=str(artifacts_dir(tmp_path) / "viewer_wipe.png"), full_page=False)
    assert errors == []
    context.close()


def test_index_sorts_by_a_clicked_column(report_dir, browser, tmp_path):
    context = browser.new_context(viewport=VIEWPORT)
    page = context.new_page()
    page.goto((report_dir / "index.html").as_uri(), wait_until="load")
    headers = page.locator("table.pv-index th")
    labels = [headers.nth(i).text_content() for i in range(headers.count())]
    col = labels.index("material")
    page.click("table.pv-index th >> text=material")
    assert page.get_attribute("table.pv-index", "data-sorted") == "material asc"
    values = page.eval_on_selector_all("table.pv-index tbody tr",
                                       f"rows => rows.map(r => r.cells[{col}].getAttribute('data-v'))")
    assert values == sorted(values)
    page.click("table.pv-index th >> text=material")
    assert page.get_attribute("table.pv-index", "data-sorted") == "material desc"
    page.screenshot(path=str(artifacts_dir(tmp_path) / "index_sorted.png"))
    context.close()


def test_viewer_readout_zoom_colour_bar_and_wipe_labels(report_dir, browser, tmp_path):
    """The pointer's pixel is read out with the values NumPy decodes from the page's own images; zoom scales the
    canvas pixel-exactly; the residual's colour bar and the wipe's side labels show in their modes only."""
    context, page, errors = _viewer_page(browser, report_dir)
    sel = ".pv-viewer canvas"
    h, w = int(page.get_attribute(sel, "height")), int(page.get_attribute(sel, "width"))
    ref, ph = _embedded_linear(page, "reference (RGBE)"), _embedded_linear(page, "Phong (RGBE)")
    box = page.locator(sel).bounding_box()
    x, y = w // 3, h // 2
    page.mouse.move(box["x"] + (x + 0.5) * box["width"] / w, box["y"] + (y + 0.5) * box["height"] / h)
    assert page.get_attribute(".pv-readout", "data-pixel") == f"{x},{y}"
    text = page.text_content(".pv-readout")
    shown = [float(v) for v in re.findall(r"[-+]?\d+\.?\d*(?:e[-+]?\d+)?", text.split(":", 1)[1])]
    # after "pixel (x, y):", reference rgb, Phong rgb, residual: 4 significant digits each (toPrecision(4))
    assert len(shown) == 7, text
    np.testing.assert_allclose(shown[0:3], ref[y, x], rtol=1e-3, atol=1e-12)
    np.testing.assert_allclose(shown[3:6], ph[y, x], rtol=1e-3, atol=1e-12)
    np.testing.assert_allclose(shown[6], (ref[y, x] - ph[y, x]).mean(), rtol=2e-3, atol=1e-6)
    assert not page.is_visible(".pv-bar") and not page.is_visible(".pv-wipe-sides")
    page.click("button[data-mode='residual']")
    assert page.is_visible(".pv-bar") and not page.is_visible(".pv-wipe-sides")
    page.click("button[data-mode='wipe']")
    assert page.is_visible(".pv-wipe-sides") and not page.is_visible(".pv-bar")
    assert "reference" in page.text_content(".pv-wipe-sides span:first-child")
    assert "Phong" in page.text_content(".pv-wipe-sides span:last-child")
    width1 = page.locator(sel).bounding_box()["width"]
    page.select_option(".pv-zoom", "4")
    assert page.locator(sel).bounding_box()["width"] == pytest.approx(4 * width1, rel=1e-3)
    assert page.eval_on_selector(sel, "c => getComputedStyle(c).imageRendering") == "pixelated"
    page.screenshot(path=str(artifacts_dir(tmp_path) / "viewer_zoom.png"), full_page=False)
    assert errors == []
    context.close()


def test_the_page_opens_with_its_warnings_then_the_culprit(report_dir, browser, tmp_path):
    """The rough plastic's page: the first verdict sentence is fit.json's culprit sentence, and any warnings box
    stands above it."""
    import json

    doc = json.loads((report_dir / "fit.json").read_text())
    v = doc["materials"]["blue_plastic"]["verdict"]
    assert v["culprit"] in ("none", "material", "transport", "both", "undetermined")
    context = browser.new_context(viewport=VIEWPORT)
    page = context.new_page()
    page.goto((report_dir / "blue_plastic.html").as_uri(), wait_until="load")
    first = page.locator("p.verdict").first
    assert first.text_content() == v["sentence"]
    if page.locator(".pv-warnings").count():
        assert page.locator(".pv-warnings").bounding_box()["y"] < first.bounding_box()["y"]
    page.screenshot(path=str(artifacts_dir(tmp_path) / "verdict.png"))
    context.close()
