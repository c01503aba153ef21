"""The scaling study (``spacetrees bench --scaling``): its fits on synthetic data of known growth, its
scene family and rays, its guards, and a quick study on tiny sizes (schema and contents, never speed)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from spacetrees import bench
from spacetrees.accel import structure_class
from spacetrees.bench import scaling

N = np.array([1e3, 3e3, 1e4, 3e4, 1e5, 3e5, 1e6, 3e6, 1e7])


def _noisy(y, seed=0, level=0.01):
    return y * np.exp(np.random.default_rng(seed).normal(0, level, len(y)))


@pytest.mark.parametrize("a", [0.8, 1.0, 1.25])
def test_fit_build_recovers_the_exponent(a):
    f = scaling.fit_build(N, _noisy(3e-7 * N ** a))
    assert f["a"] == pytest.approx(a, abs=0.02)
    assert f["residual_power"] < 0.03 and f["points"] == len(N)
    assert f["better"] == "n^a"


def test_fit_build_prefers_n_log_n_when_it_is():
    t = 2e-8 * N * np.log2(N)
    f = scaling.fit_build(N, t)
    assert f["better"] == "n log n" and f["residual_nlogn"] < 1e-12
    assert f["c"] == pytest.approx(2e-8, rel=1e-9)
    assert 1.0 < f["a"] < 1.15  # n log n looks like n^1.07 over 1e3..1e7


@pytest.mark.parametrize("model, y", [
    ("a*log(n)+b", 40.0 * np.log(N) + 100.0),
    ("c*n^(1/3)+d", 2.0 * np.cbrt(N) + 5.0),
    ("k*n^e", 0.5 * N ** 0.7),
])
def test_fit_per_ray_picks_the_true_model(model, y):
    f = scaling.fit_per_ray(N, _noisy(y, level=0.002))
    assert f["best"] == model, f
    assert f["models"][model]["residual"] < 0.01
    assert set(f["models"]) == set(scaling.PER_RAY_MODELS)


def test_fit_per_ray_parameters():
    f = scaling.fit_per_ray(N, 40.0 * np.log(N) + 100.0)
    assert f["models"]["a*log(n)+b"]["params"] == pytest.approx({"a": 40.0, "b": 100.0})
    g = scaling.fit_per_ray(N, 0.5 * N ** 0.7)
    assert g["e"] == pytest.approx(0.7) and g["models"]["k*n^e"]["params"]["k"] == pytest.approx(0.5)


def test_fits_need_three_points_and_drop_bad_ones():
    assert scaling.fit_build([1e3, 1e4], [1.0, 2.0]) is None
    assert scaling.fit_per_ray([1e3, 1e4, 1e5], [1.0, np.nan, 0.0]) is None
    f = scaling.fit_build([1e3, 1e4, 1e5, 1e6], [1e-3, 1e-2, np.nan, 1.0])
    assert f["points"] == 3 and f["a"] == pytest.approx(1.0)


@pytest.mark.parametrize("n", [100, 1000, 20000])
def test_torus_is_closed_and_near_the_size_asked(n):
    s = scaling.torus(n)
    assert abs(s.n_triangles - n) / n < 0.1
    edges = np.sort(s.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)  # every edge shared by exactly two triangles
    lo, hi = scaling.family_bounds("torus")
    assert np.all(s.bounds[0] >= lo - 1e-12) and np.all(s.bounds[1] <= hi + 1e-12)


def test_family_rays_are_the_same_at_every_size():
    a = scaling.family_rays("torus", (8, 4), 50, seed=3)
    b = scaling.family_rays("torus", (8, 4), 50, seed=3)
    for k in ("camera", "random"):
        assert a[k][0].shape == (32 if k == "camera" else 50, 3)
        np.testing.assert_array_equal(a[k][0], b[k][0])
        np.testing.assert_array_equal(a[k][1], b[k][1])
        assert np.array_equal(a[k][0], a[k][0].astype(np.float32))  # float32-rounded


def test_guards_skip_with_a_reason():
    cfg = scaling.make_scaling_config(sizes=[1000], brute_rays=4096, brute_max_work=5e8, max_build_seconds=60,
                                      max_memory_gb=1.0)
    bvh = structure_class("bvh")
    assert scaling._guard("brute", 200_000, None, cfg, structure_class("brute")).startswith("n x rays")
    assert scaling._guard("bvh", 10_000, None, cfg, bvh) is None
    last = {"triangles": 1_000_000, "build_seconds": 10.0, "nbytes": 10**8, "peak_rss_growth": 2 * 10**8}
    assert "build predicted" in scaling._guard("bvh", 10_000_000, last, cfg, bvh)
    last["build_seconds"] = 1.0
    assert "peak memory predicted at 1.9 GiB" in scaling._guard("bvh", 10_000_000, last, cfg, bvh)
    assert scaling._guard("bvh", 2_000_000, last, cfg, bvh) is None


def test_bad_options_are_value_errors():
    with pytest.raises(ValueError, match="families"):
        scaling.make_scaling_config(families=["teapots"])
    with pytest.raises(ValueError, match="unknown structure"):
        scaling.make_scaling_config(structures=["bvhh"])
    with pytest.raises(ValueError, match="repeats"):
        scaling.make_scaling_config(repeats=0)


def test_memory_readings():
    assert scaling.rss_bytes() > 0
    scaling.reset_peak_rss()
    assert scaling.peak_rss_bytes() >= scaling.rss_bytes() * 0.5


def test_quick_study_through_the_bench(tmp_path, capsys):
    argv = ["--scaling", "--quick", "--sizes", "200,800,3200", "--structures", "bvh,brute", "--camera", "16x16",
            "--random-rays", "300", "--repeats", "1", "--no-progress", "--out", str(tmp_path)]
    assert bench.main(argv) == 0
    printed = capsys.readouterr().out
    assert "Scaling study" in printed and "bvh" in printed and "camera rays" in printed
    assert (tmp_path / "scaling.png").stat().st_size > 1000
    res = json.loads((tmp_path / "scaling.json").read_text())
    assert res["config"]["thread_counts"] == sorted({1, res["config"]["threads"]})
    fam = res["families"]["torus"]
    assert len(fam["sizes"]) == 3
    rows = [r for r in fam["rows"] if r["structure"] == "bvh"]
    assert [r["status"] for r in rows] == ["ok"] * 3
    for r in rows:
        assert r["build_seconds"] > 0 and r["nbytes"] > 0 and r["peak_rss"] > 0
        for set_name in ("camera", "random"):
            e = r["rays"][set_name]
            assert e["nodes_per_ray"] > 0 and e["tests_per_ray"] > 0 and 0 < e["hit_fraction"] <= 1
            for th in res["config"]["thread_counts"]:
                assert e[f"threads_{th}"]["ns_per_ray"] > 0
    assert rows[0]["rays"]["camera"]["rays"] == 256 and rows[0]["rays"]["random"]["rays"] == 300
    f = fam["fits"]["bvh"]
    assert f["max_triangles"] == rows[-1]["triangles"] and f["build"]["points"] == 3
    assert f["camera"]["tests"]["best"] in scaling.PER_RAY_MODELS
    brute = [r for r in fam["rows"] if r["structure"] == "brute"]
    assert all(r["status"] == "ok" for r in brute)
    # brute tests every triangle on every ray
    assert brute[-1]["rays"]["random"]["tests_per_ray"] == pytest.approx(brute[-1]["triangles"], rel=0.01)
    assert fam["stopped"]["bvh"] == "reached the largest size asked for"
