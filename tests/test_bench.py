"""The benchmark runner ``spacetrees bench`` on tiny configurations: schema and contents, never speed."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from spacetrees import bench
from spacetrees.bench import peers

TINY = ["--scenes", "cornell,sphere:triangles=320", "--structures", "bvh", "--camera", "24x16",
        "--random-rays", "500", "--stats-rays", "200", "--repeats", "1", "--no-progress"]
RAY_KEYS = {"query", "n", "seconds", "seconds_all", "mrays_per_s", "kernel_mrays_per_s", "nodes_per_ray",
            "tests_per_ray", "mailbox_skips_per_ray", "stats_rays", "hit_fraction", "measured_ns_per_ray"}


def _targets():
    """``benchmarks/targets.py`` (the project's bars), imported from its file."""
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "targets.py"
    spec = importlib.util.spec_from_file_location("targets", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _config(**kw):
    base = dict(scenes=["cornell", "sphere:triangles=320"], structures=["bvh"], camera=(16, 12), random_rays=300,
                stats_rays=100, repeats=1, progress=False, plot=False, peers=[], embree_processes=False)
    base.update(kw)
    return bench.make_config(**base)


def test_main_writes_json_plot_and_table(tmp_path, capsys):
    assert bench.main(TINY + ["--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "Throughput" in printed and "bvh" in printed
    assert "Bars" not in printed  # the project's targets are not the library's: benchmarks/targets.py
    assert (tmp_path / "bench.png").stat().st_size > 1000
    res = json.loads((tmp_path / "bench.json").read_text())
    assert {"created", "config", "machine", "first_call", "scenes", "rows", "cost_model", "notes"} <= set(res)
    assert "bars" not in res
    m = res["machine"]
    assert {"cpu", "cores", "numba", "numpy", "embreex", "open3d", "threads"} <= set(m)
    assert res["config"]["threads"] == m["threads"] >= 1
    assert [s["scene"] for s in res["scenes"]] == ["cornell", "sphere:triangles=320"]  # smallest first
    assert res["scenes"][1]["triangles"] == 320 and res["scenes"][1]["rays"]["coherent"] == 24 * 16
    assert "build_seconds" in res["first_call"]["bvh"]
    by = {(r["scene"], r["structure"]): r for r in res["rows"]}
    for scene in ("cornell", "sphere:triangles=320"):
        row = by[(scene, "bvh")]
        assert row["status"] == "ok" and row["kind"] == "spacetrees" and row["threads"] == m["threads"]
        assert row["build_seconds"] > 0 and row["bytes_per_triangle"] > 0 and row["info"]["sah_cost"] > 0
        assert set(row["rays"]) == {"coherent", "incoherent", "shadow"}
        for name, e in row["rays"].items():
            assert RAY_KEYS <= set(e), name
            assert e["mrays_per_s"] > 0 and e["nodes_per_ray"] > 0
            assert e["query"] == ("occluded" if name == "shadow" else "closest")
        assert row["rays"]["incoherent"]["n"] == 500
        for peer in ("embree", "open3d"):
            p = by[(scene, peer)]
            assert p["kind"] == "peer"
            if p["status"] != "ok":  # the bench extra is not installed
                assert p["status"].startswith("unavailable: ")
                continue
            assert p["build_seconds"] > 0 and p["rays"]["coherent"]["mrays_per_s"] > 0
            assert row["rays"]["coherent"][f"ratio_vs_{peer}"] > 0
        if by[(scene, "embree")]["status"] == "ok":
            emb = by[(scene, "embree")]["rays"]
            assert emb["coherent"]["basis"] in ("1 thread", f"{m['threads']} processes")
            assert "mrays_per_s_1thread" in emb["incoherent"]
            for name, e in row["rays"].items():
                a = e["agreement"]
                assert a["reference"] == "embree" and a["rays"] == e["n"]
                assert a["hit_mismatch_fraction"] <= 0.02, (scene, name, a)
                if name != "shadow":
                    assert a["t_rel_err_max"] < 1e-3
            assert row["build_ratio_vs_embree"] > 0
    cm = res["cost_model"]
    assert cm["B_ns"] >= 0 and cm["I_ns"] >= 0 and cm["rows"] == 4
    assert all("model_ns_per_ray" in e for r in res["rows"] if r["kind"] == "spacetrees"
               for k, e in r["rays"].items() if k != "shadow")
    # the project's bars, from the bench.json the command wrote
    targets = _targets()
    assert targets.main([str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("Bars") and "BVH closest hit >= 0.75x Embree: sphere:triangles=320 coherent" in printed
    items = targets.bars(targets.load(tmp_path / "bench.json"))
    assert {b["bar"] for b in items} >= {"bvh-vs-embree", "bvh-build"}
    for b in items:
        assert b["scene"] == "sphere:triangles=320"  # cornell is in no bar
        if by[(b["scene"], "embree")]["status"] != "ok":
            assert b["ratio"] is None and b["met"] is None
        elif b["bar"] == "bvh-vs-embree":
            assert b["ratio"] > 0 and b["met"] is (b["ratio"] >= 0.75) and b["kernel_ratio"] > 0


def test_peer_unavailable_skips_and_limits(monkeypatch):
    def broken(self):
        raise ImportError("no embreex here")

    monkeypatch.setattr(peers.Embree, "_import", broken)
    res = bench.run(_config(peers=["embree"], max_triangles={"bvh": 100}, max_query_seconds=0.0))
    by = {(r["scene"], r["structure"]): r for r in res["rows"]}
    assert by[("cornell", "embree")]["status"] == "unavailable: ImportError: no embreex here"
    assert any("embree unavailable" in n for n in res["notes"])
    assert by[("sphere:triangles=320", "bvh")]["status"] == "skipped (320 triangles > limit 100 for bvh)"
    row = by[("cornell", "bvh")]
    assert row["status"] == "ok"
    for e in row["rays"].values():  # no time at all: counters only
        assert e["status"] == "skipped (--max-query-seconds 0)" and e["nodes_per_ray"] > 0
        assert "mrays_per_s" not in e and "agreement" not in e
    assert res["scenes"][0]["shadow_rays_from"] == "bvh"
    text = bench.format_report(res)
    assert "skipped (320 triangles" in text and "unavailable: ImportError" in text


def test_slow_structures_are_timed_on_a_subset():
    res = bench.run(_config(scenes=["cornell"], random_rays=3000, max_query_seconds=1e-9, shadows=False))
    e = res["rows"][0]["rays"]["incoherent"]
    assert e["n"] == 3000 and e["timed_rays"] == bench.WARMUP_RAYS and "strided rays of 3000" in e["subset"]
    assert e["mrays_per_s"] > 0 and len(e["seconds_all"]) == 1
    assert "subset" not in res["rows"][0]["rays"]["coherent"]  # 192 camera rays: all of them
    assert "* timed on an evenly strided subset" in bench.format_report(res)


def test_cost_model_fit_recovers_known_costs():
    rng = np.random.default_rng(1)
    nodes, tests = rng.uniform(5, 100, 12), rng.uniform(1, 50, 12)
    fit = bench.fit_cost_model(list(zip(nodes, tests, 3e-9 * nodes + 7e-9 * tests)))
    assert fit["B_ns"] == pytest.approx(3.0) and fit["I_ns"] == pytest.approx(7.0) and fit["rows"] == 12
    assert fit["median_rel_err"] < 1e-9
    # a negative unconstrained coefficient is clamped: the model stays physical
    fit = bench.fit_cost_model([(10, 1, 1e-8), (20, 1, 2e-8), (1, 100, 1e-8)])
    assert fit["B_ns"] >= 0 and fit["I_ns"] >= 0
    assert bench.fit_cost_model([(1, 1, 1e-9)]) is None


def test_agreement_counts_mismatches():
    t_ref = np.array([1.0, 2.0, np.inf, 4.0])
    p_ref = np.array([0, 1, -1, 3])
    a = bench.agreement(np.array([1.0, 2.0 * (1 + 1e-6), 5.0, np.inf]), np.array([0, 2, 7, -1]), t_ref, p_ref, "x")
    assert a["hit_mismatches"] == 2 and a["only_here"] == 1 and a["only_reference"] == 1
    assert a["t_rel_err_max"] == pytest.approx(1e-6) and a["prim_differs_fraction"] == 0.5
    o = bench.occlusion_agreement(np.array([True, False]), np.array([True, True]), "x")
    assert o["hit_mismatches"] == 1 and o["only_reference"] == 1


def test_scene_specs(tmp_path):
    import trimesh

    assert bench.parse_scene_spec("uniform:objects=8:subdivisions=0") == ("uniform", {"objects": 8, "subdivisions": 0})
    with pytest.raises(ValueError, match="key=value"):
        bench.parse_scene_spec("sphere:20000")
    with pytest.raises(ValueError, match="unknown scene"):
        bench.resolve_scenes(["nosuchscene"], str(tmp_path))
    scenes, notes = bench.resolve_scenes(["meshes"], str(tmp_path / "absent"))
    assert scenes == [] and "no mesh files" in notes[0]
    trimesh.creation.box().export(tmp_path / "box.obj")
    scenes, notes = bench.resolve_scenes(["meshes", "box", str(tmp_path / "box.obj"), "cornell"], str(tmp_path))
    assert [s[0] for s in scenes] == ["box", "cornell"] and notes == []
    assert scenes[0][2]().n_triangles == 12


def test_rays_are_float32_and_seeded():
    from spacetrees import demo_scene

    s = demo_scene("cornell")
    O, D = bench.random_rays(s, 100, 3)
    O2, _ = bench.random_rays(s, 100, 3)
    assert O.dtype == D.dtype == np.float32 and np.array_equal(O, O2)
    lo, hi = s.bounds
    assert np.all(O >= lo.astype(np.float32) - 1e-6) and np.all(O <= hi.astype(np.float32) + 1e-6)
    np.testing.assert_allclose(np.linalg.norm(D, axis=1), 1, rtol=1e-6)
    assert len(bench.strided(10, 100)) == 10 and bench.strided(1000, 10)[-1] == 900


def test_cli_has_bench():
    from spacetrees import cli

    args = cli.build_parser().parse_args(["bench", "--quick", "--threads", "1"])
    assert args.func is bench.command._cmd_bench and args.quick and args.threads == 1
    cfg = bench.config_from_args(args)
    assert cfg["camera"] == (256, 256) and cfg["repeats"] == 1 and cfg["scenes"] == list(bench.QUICK_SCENES)
    assert cli.main(["bench", "--threads", "0"]) == 2


def test_targets_judge_the_measured_rows(tmp_path, capsys):
    targets = _targets()

    def row(scene, structure, kind, mrays, build=1.0, status="ok"):
        rays = {s: {"mrays_per_s": mrays, "kernel_mrays_per_s": 2 * mrays} for s in ("coherent", "incoherent")}
        return {"scene": scene, "structure": structure, "kind": kind, "status": status, "build_seconds": build,
                "info": {"sah_cost": 3.0}, "rays": rays if status == "ok" else {}}

    res = {"scenes": [{"scene": "stadium:triangles=9", "family": "stadium"}, {"scene": "bunny", "family": "meshes"}],
           "rows": [row("stadium:triangles=9", "bvh", "spacetrees", 1.0, build=3.0),
                    row("stadium:triangles=9", "embree", "peer", 2.0),
                    row("stadium:triangles=9", "grid", "spacetrees", 1.0),
                    row("stadium:triangles=9", "nested_grid", "spacetrees", 6.0),
                    row("bunny", "bvh", "spacetrees", 1.0),
                    row("bunny", "kdtree", "spacetrees", 0.0, status="skipped (too big)")]}
    items = {(b["bar"], b["scene"], b["rays"]): b for b in targets.bars(res)}
    emb = items[("bvh-vs-embree", "stadium:triangles=9", "coherent")]
    assert emb["ratio"] == 0.5 and emb["met"] is False and emb["kernel_ratio"] == 1.0
    assert items[("nested-vs-grid", "stadium:triangles=9", "incoherent")]["met"] is True
    octree = items[("octree-vs-grid", "stadium:triangles=9", "coherent")]
    assert octree["ratio"] is None and octree["missing"] == "octree: not measured"
    kd = items[("kdtree-vs-bvh", "bunny", "coherent")]
    assert kd["met"] is None and kd["missing"] == "kdtree: skipped (too big)"
    build = items[("bvh-build", "stadium:triangles=9", None)]
    assert build["ratio"] == 3.0 and build["met"] is False and build["sah_cost"] == 3.0
    assert not any(b["scene"] == "bunny" and b["bar"] == "bvh-vs-embree" for b in items.values())
    (tmp_path / "bench.json").write_text(json.dumps(res))
    assert targets.main([str(tmp_path / "bench.json")]) == 0
    assert targets.main([str(tmp_path), "--strict", "--json", str(tmp_path / "bars.json")]) == 1
    text = capsys.readouterr().out
    assert "[NOT MET] BVH closest hit >= 0.75x Embree: stadium:triangles=9 coherent: ratio 0.50 (kernel alone 1.00)" \
        in text and "[MET] nested grid >= 5x the uniform grid" in text and "[n/a] octree vs uniform grid" in text
    assert len(json.loads((tmp_path / "bars.json").read_text())) == len(items)


def test_structures_and_their_queries_come_from_the_registry(monkeypatch):
    import spacetrees as st
    from spacetrees.accel import RAY_QUERIES, structure_class
    from spacetrees.bench import measure_structures

    assert measure_structures.structure_names() == [s for s in st.structures() if s != "brute"]
    assert measure_structures.structure_names(["brute"]) == ["brute"]
    with pytest.raises(ValueError, match="unknown structure"):
        measure_structures.structure_names(["nope"])
    # a structure that answers no occlusion query is given no shadow rays
    monkeypatch.setattr(structure_class("bvh"), "CAPABILITIES", RAY_QUERIES - {"occluded"})
    res = bench.run(_config(scenes=["cornell"]))
    e = res["rows"][0]["rays"]
    assert e["shadow"] == {"query": "occluded", "n": res["scenes"][0]["rays"]["shadow"],
                           "status": "skipped (bvh has no occluded query)"}
    assert e["coherent"]["mrays_per_s"] > 0 and "occluded_seconds" not in res["first_call"]["bvh"]
    assert "shadow: skipped (bvh has no occluded query)" in bench.format_report(res)
