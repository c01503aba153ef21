"""``spacetrees report``: one self-contained HTML page (no network), every image inlined, decodable and
not blank; loaded in headless Chromium with no console messages and every image decoded and not blank."""

from __future__ import annotations

import base64
import io
import re
import shutil
import subprocess

import numpy as np
import pytest
from PIL import Image

import spacetrees as st
from spacetrees.cli import main
from spacetrees.report import write_report

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or (
    "/usr/bin/chromium" if shutil.os.path.exists("/usr/bin/chromium") else None)


@pytest.fixture(scope="session")
def report(tmp_path_factory):
    path = tmp_path_factory.mktemp("report") / "report.html"
    scene = st.demo_scene("stadium", triangles=1500)
    out = write_report(scene, path, ["bvh", "octree", "kdtree"], (64, 48), repeats=1)
    return path, out


def _images(page):
    return re.findall(r'<img src="([^"]+)"', page)


def test_page_is_self_contained(report):
    path, out = report
    page = path.read_text()
    assert page.startswith("<!DOCTYPE html>")
    assert not re.search(r'(src|href)="(https?:)?//', page), "the page must not reach the network"
    uris = _images(page)
    # table plot + 3 structure pictures + 2 heat maps x 3 + 4 planar pictures
    assert len(uris) == out["images"] == 1 + 3 + 6 + 4
    for uri in uris:
        assert uri.startswith("data:image/png;base64,")
        img = np.asarray(Image.open(io.BytesIO(base64.b64decode(uri.split(",", 1)[1]))).convert("RGB"))
        assert img.size and float(img.astype(float).std()) > 5.0
    assert [r["structure"] for r in out["rows"]] == ["bvh", "octree", "kdtree"]
    assert all(r["mrays_s"] > 0 and r["nodes"] > 0 for r in out["rows"])
    for name in ("bvh", "octree", "kdtree", "quadtree"):
        assert name in page


def test_report_command(tmp_path):
    out = tmp_path / "r.html"
    assert main(["report", "cornell", "-o", str(out), "--structures", "bvh", "--size", "64x48", "--repeats", "1",
                 "--no-planar"]) == 0
    assert len(_images(out.read_text())) == 1 + 1 + 2
    assert main(["report", "cornell", "-o", str(out), "--structures", "nope"]) == 2


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (Debian package 'chromium')")
def test_page_loads_in_headless_chromium(report, tmp_path):
    path, out = report
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
           "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}", "--enable-logging=stderr", "--v=0",
           "--virtual-time-budget=10000", "--dump-dom", path.resolve().as_uri()]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    body = re.search(r"<body([^>]*)>", run.stdout)
    assert body, run.stdout[:500]
    attrs = dict(re.findall(r'data-(\w+)="(\d+)"', body.group(1)))
    assert attrs.get("images") == str(out["images"])
    assert attrs["loaded"] == attrs["images"] and attrs["nonblank"] == attrs["images"] and attrs["errors"] == "0"
    console = [line for line in run.stderr.splitlines() if ":CONSOLE" in line]
    assert not console, console
