"""The renderer (shadow rays, shadow caching, reflections) and the command line."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

import spacetrees as st
from spacetrees.cli import main
from spacetrees.render import render


def test_render_shadows_and_cache_agree():
    scene = st.demo_scene("cornell")
    accel = st.build(scene, "bvh")
    cam = st.Camera.default_for(scene, 64, 48)
    img, stats = render(accel, cam, shadow_cache=True)
    img2, stats2 = render(accel, cam, shadow_cache=False)
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8
    np.testing.assert_array_equal(img, img2)  # the cache changes the work, never the image
    assert stats["shadow_cache_hits"] > 0
    assert stats["shadow_traversals"] + stats["shadow_cache_hits"] == stats["shadow_rays"]
    assert stats2["shadow_traversals"] == stats2["shadow_rays"]
    # shadows are real: without them the image is brighter somewhere and never darker
    img3, _ = render(accel, cam, shadows=False)
    assert (img3.astype(int) >= img.astype(int) - 1).all() and (img3 > img).any()


def test_render_reflection_bounces():
    scene = st.demo_scene("stadium", triangles=3000)
    accel = st.build(scene, "bvh")
    cam = st.Camera.default_for(scene, 48, 32)
    _, s0 = render(accel, cam, bounces=0)
    _, s1 = render(accel, cam, bounces=2)
    assert s0["secondary_rays"] == 0 and s1["secondary_rays"] > 0


def test_cli_render_info_demo(tmp_path, capsys):
    out = tmp_path / "r.png"
    assert main(["render", "cornell", "-o", str(out), "--size", "40x30"]) == 0
    assert Image.open(out).size == (40, 30)
    assert main(["info", "cornell"]) == 0
    assert "sah_cost" in capsys.readouterr().out
    demo = tmp_path / "demo.png"
    assert main(["demo", "--scene", "cornell", "-o", str(demo), "--size", "32x24", "--structures", "bvh"]) == 0
    text = capsys.readouterr().out
    assert "bvh" in text and "Mrays/s" in text and demo.exists()


def test_cli_errors(capsys):
    assert main(["render", "/nonexistent/mesh.obj"]) == 2
    assert "error" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["render", "cornell", "--size", "big"])
