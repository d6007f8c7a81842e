"""The HTML report in a real browser: Debian's headless Chromium loads it without errors, every image decodes,
and a screenshot is saved (tests/artifacts/report_screenshot.png)."""

import os
import re
import shutil
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ARTIFACTS = os.path.join(ROOT, "tests", "artifacts")


def chromium(*args, timeout=120):
    exe = shutil.which("chromium")
    assert exe, "chromium is not installed (tools/env.sh installs Debian's chromium when run as root)"
    return subprocess.run([exe, "--headless", "--no-sandbox", "--disable-gpu", "--enable-logging=stderr", "--v=0",
                           "--virtual-time-budget=10000", *args], capture_output=True, text=True, timeout=timeout)


def test_report_renders_in_chromium(tmp_path):
    out = tmp_path / "rep"
    env = {**os.environ, "PHONGVAL_CACHE": str(tmp_path / "cache")}
    r = subprocess.run([sys.executable, "-m", "phongval", "validate",
                        os.path.join(ROOT, "reference_scenes", "roughplastic_sphere_spot.xml"), "--resolution",
                        "64x48", "--spp", "32", "--batches", "4", "--steps", "500", "--material", "blue_plastic",
                        "--out", str(out)], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    page = out / "blue_plastic.html"
    dom = chromium("--dump-dom", page.as_uri())
    assert dom.returncode == 0, dom.stderr[-2000:]
    loaded = re.search(r'data-images-loaded="(\d+)/(\d+)"', dom.stdout)
    assert loaded, dom.stdout[-500:]
    ok, total = int(loaded.group(1)), int(loaded.group(2))
    assert total >= 3 and ok == total  # strip, angles, corner: all decoded
    errors = [ln for ln in dom.stderr.splitlines() if re.search(r"Uncaught|ERR_FILE|Failed to load", ln)]
    assert not errors, errors
    os.makedirs(ARTIFACTS, exist_ok=True)
    shot = os.path.join(ARTIFACTS, "report_screenshot.png")
    s = chromium(f"--screenshot={shot}", "--window-size=1100,1600", page.as_uri())
    assert s.returncode == 0 and os.path.getsize(shot) > 20000, s.stderr[-1000:]
    # the index page loads too and links the material page
    idx = chromium("--dump-dom", (out / "index.html").as_uri())
    assert "blue_plastic.html" in idx.stdout
