"""The HTML viewer loads in a real headless browser, without console errors, and draws."""
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="Debian chromium is not installed (make test installs it)")


def _browser(html: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--enable-logging=stderr",
                           "--v=0", "--virtual-time-budget=8000", *extra, html.as_uri()],
                          capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    from anklelang.compiler import compile_file
    from anklelang.viewer import write_viewer

    out = tmp_path_factory.mktemp("view") / "model.html"
    model = compile_file(ROOT / "specs" / "refined.ankle")
    write_viewer(model, out)
    return out, model


def test_page_is_self_contained(page):
    out, _ = page
    text = out.read_text()
    assert not re.search(r"<script[^>]+src=", text), "page must not load external scripts"
    assert "http://" not in text and "https://" not in text.replace("https://creativecommons", "")


def test_page_renders_without_console_errors(page):
    out, _ = page
    res = _browser(out, "--dump-dom")
    consoles = [l for l in res.stderr.splitlines() if "CONSOLE" in l]
    assert consoles == [], consoles
    m = re.search(r'data-ink="(\d+)"', res.stdout)
    assert m, res.stdout[-2000:]
    assert int(m.group(1)) > 2000, "canvas looks blank"
    assert "data-error" not in res.stdout


def test_screenshot_is_not_blank(page, tmp_path):
    import matplotlib.image as mpimg
    import numpy as np

    out, _ = page
    png = tmp_path / "shot.png"
    _browser(out, f"--screenshot={png}", "--window-size=1100,900")
    img = mpimg.imread(png)
    assert img.shape[0] > 100
    # many distinct colours = shaded bones and fibers were drawn
    colours = np.unique((img[..., :3] * 255).astype(int).reshape(-1, 3), axis=0)
    assert len(colours) > 200


def test_payload_has_every_fiber_and_group(page):
    from anklelang.viewer import build_payload

    _, model = page
    data = build_payload(model)
    n_ir = sum(fs.n for _, fs in model.fiber_sets())
    assert sum(len(f["origin"]) for f in data["fibers"]) == n_ir
    assert {"deltoid", "lateral", "syndesmotic", "IOM"} <= set(data["groups"])
    assert len(data["cartilage"]) == len(model.cartilage)
