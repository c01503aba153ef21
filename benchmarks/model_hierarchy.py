"""Hierarchies from the model against the SAH build: cost ``n*B + m*I`` measured, and volume mixes.

    python benchmarks/model_hierarchy.py [--subdivisions 4] [--rays 100000] [--repeats 5] [--threads 2] [--quick]

Scenes: the articulated human figure (``demo_scene("figure")``, 15 parts in a 5-level node graph)
written to ``OUT/figure.glb`` and read back; ``cornell_box.obj`` (8 OBJ groups); ``kitchen.ply`` with
its 3,729 connected components as the objects (1,551 hold non-degenerate triangles; the file is one
merged mesh, so this is a flat hierarchy of objects recovered from it, not the artist's). For each
scene and configuration: build time (volume fits included), the SAH cost of the tree as traversed
(``info()["sah_cost_wide"]``, the same formula for every tree), volume tests ``n`` and triangle tests
``m`` per ray and ``n + m`` (the cost ``n*B + m*I`` in the SAH's units), the closest-hit kernel's
time per ray (the compiled walk alone; configurations alternated in each of ``--repeats`` rounds,
medians) on camera rays and random rays, and whether every ray hit the same triangle at the same ``t``
as the flat SAH tree. ``B, I`` fitted over the box trees' rows (``spacetrees.bench.model``) go to the
JSON. Writes ``OUT/model_hierarchy.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

import spacetrees as st
from spacetrees import _config
from spacetrees._kernels.queries import CLOSEST, no_outputs
from spacetrees._kernels.rays import prepare_rays
from spacetrees.bench.model import fit_cost_model

#: (label, options): the flat SAH tree first (the baseline), then the model's hierarchy with volume mixes.
CONFIGS = (
    ("flat SAH, boxes", {}),
    ("model, boxes", {"hierarchy": "model"}),
    ("model, spheres", {"hierarchy": "model", "volume": "sphere"}),
    ("model, OBBs", {"hierarchy": "model", "volume": "obb"}),
    ("model: spheres on the model's levels, boxes below", {"hierarchy": "model", "model_volume": "sphere"}),
    ("model: OBBs on the model's levels, boxes below", {"hierarchy": "model", "model_volume": "obb"}),
    ("model: spheres at levels 0-1, boxes below", {"hierarchy": "model", "volume": ("sphere", "sphere", "aabb")}),
    ("flat SAH: spheres at levels 0-1, boxes below", {"volume": ("sphere", "sphere", "aabb")}),
)


def _meshes_dir():
    for p in (Path(__file__).resolve().parents[1].parent / "shared" / "meshes", Path("/work/shared/meshes")):
        if p.exists():
            return p
    return Path(os.environ.get("SPACETREES_MESHES", "."))


def kitchen_objects(path):
    """The kitchen with one geometry id per connected component (shared vertices)."""
    import trimesh

    mesh = trimesh.load(path, process=False)
    parts = trimesh.graph.connected_components(mesh.face_adjacency, nodes=np.arange(len(mesh.faces)), min_len=1)
    geom = np.empty(len(mesh.faces), np.int32)
    for g, faces in enumerate(sorted(parts, key=lambda f: int(np.min(f)))):
        geom[faces] = g
    scene = st.Scene(mesh.vertices, mesh.faces, geom, [f"part_{g}" for g in range(len(parts))])
    scene.up = (0.0, 1.0, 0.0)
    return scene


def scenes(args, out):
    found = []
    glb = out / "figure.glb"
    st.demo_scene("figure", subdivisions=args.subdivisions, path=glb)
    found.append((f"figure.glb ({args.subdivisions} subdivisions)", st.load(glb)))
    meshes = _meshes_dir()
    if (meshes / "cornell_box.obj").exists():
        found.append(("cornell_box.obj (8 groups)", st.load(meshes / "cornell_box.obj")))
    if not args.quick and (meshes / "kitchen.ply").exists():
        found.append(("kitchen.ply (components as objects)", kitchen_objects(meshes / "kitchen.ply")))
    return found


def rays(scene, n, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = scene.bounds
    ext = hi - lo
    o = rng.uniform(lo - 0.2 * ext, hi + 0.2 * ext, (n, 3))
    d = rng.normal(size=(n, 3))
    side = int(np.sqrt(n))
    co, cd = st.Camera.default_for(scene, side, side).rays()
    return {"random": (o, d), "camera": (np.broadcast_to(co, cd.shape).reshape(-1, 3), cd.reshape(-1, 3))}


def kernel_seconds(accel, rays_):
    """Wall time of the closest-hit kernel alone on prepared rays (no validation, no packaging)."""
    O, D, TMIN, TMAX = rays_
    n = len(O)
    none_f, none_i = no_outputs()
    out = np.empty(n), np.empty(n, np.int64), np.empty(n), np.empty(n)
    t0 = time.perf_counter()
    accel._run(CLOSEST, None, O, D, TMIN, TMAX, *out, none_i, np.zeros((0, 3), np.int64))
    return time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subdivisions", type=int, default=4)
    ap.add_argument("--rays", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="figure and cornell box only, 20k rays, 3 repeats")
    ap.add_argument("--out", default="bench-results")
    args = ap.parse_args(argv)
    if args.quick:
        args.rays, args.repeats = min(args.rays, 20_000), min(args.repeats, 3)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    _config.set_threads(args.threads)
    st.build(st.demo_scene("figure", subdivisions=0), "bvh", hierarchy="model", volume=("sphere", "obb"))  # warm-up:
    load = [os.getloadavg()[0]]  # the first build of a process loads the compiled kernels
    results = []
    for name, scene in scenes(args, out):
        trees, rows = {}, []
        for label, opts in CONFIGS:
            t0 = time.perf_counter()
            trees[label] = st.build(scene, "bvh", **opts)  # the volumes' fit is part of the build
            seconds = time.perf_counter() - t0
            info = trees[label].info()
            rows.append({"scene": name, "triangles": scene.n_triangles, "config": label, "options": opts,
                         "build_s": seconds, "sah_cost_wide": info["sah_cost_wide"],
                         "model": info.get("model"), "depth": info["depth"],
                         "fit_levels": [(lv["level"], lv.get("kinds", info["volume"]), round(lv["mean"], 3))
                                        for lv in (info["fit"] or {"levels": []})["levels"]][:6]})
        sets = rays(scene, args.rays)
        prepared = {k: prepare_rays(o, d, 0.0, np.inf)[:4] for k, (o, d) in sets.items()}
        base = trees[CONFIGS[0][0]]
        for row in rows:
            accel = trees[row["config"]]
            for kind, (o, d) in sets.items():
                h, s = accel.intersect(o, d, stats=True)
                ref = base.intersect(o, d)
                row[f"{kind}_nodes"] = float(s.nodes.mean())
                row[f"{kind}_tests"] = float(s.tests.mean())
                row[f"{kind}_same_hits"] = bool(np.array_equal(h.prim, ref.prim) and np.array_equal(h.t, ref.t))
                row[f"{kind}_s"] = []
        for _ in range(args.repeats):  # configurations take turns in every round
            for row in rows:
                for kind in sets:
                    row[f"{kind}_s"].append(kernel_seconds(trees[row["config"]], prepared[kind]))
        for row in rows:
            for kind, (o, _) in sets.items():
                row[f"{kind}_ns_per_ray"] = float(np.median(row[f"{kind}_s"]) / len(o) * 1e9)
                row[f"{kind}_mrays"] = len(o) / float(np.median(row[f"{kind}_s"])) / 1e6
        results.extend(rows)
        load.append(os.getloadavg()[0])
    box_rows = [r for r in results if r["config"] in ("flat SAH, boxes", "model, boxes")]
    model = fit_cost_model([(r[f"{k}_nodes"], r[f"{k}_tests"], r[f"{k}_ns_per_ray"] * 1e-9)
                            for r in box_rows for k in ("random", "camera")])
    for r in results:
        for k in ("random", "camera"):
            if model:
                r[f"{k}_model_ns"] = r[f"{k}_nodes"] * model["B_ns"] + r[f"{k}_tests"] * model["I_ns"]
    meta = {"threads": args.threads, "load_average": load, "cpu": _cpu(), "repeats": args.repeats,
            "rays": args.rays, "cost_model": model, "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    (out / "model_hierarchy.json").write_text(json.dumps({"meta": meta, "rows": results}, indent=1, default=str))
    _print(results, meta)


def _cpu():
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def _print(results, meta):
    m = meta["cost_model"]
    print(f"{meta['cpu']}, {meta['threads']} Numba threads, load average {meta['load_average']}, "
          f"median of {meta['repeats']}, {meta['rays']} rays per set")
    print("n, m: volume tests and triangle tests per ray (measured); n + m: the cost n*B + m*I in the SAH's own "
          "units (C_t = C_i = 1, as the SAH cost column); ns/ray: the closest-hit kernel's wall time per ray")
    if m:
        print(f"(fitted over the box trees' rows: B = {m['B_ns']:.1f} ns per volume test, I = {m['I_ns']:.1f} ns per "
              f"triangle test, median error {100 * m['median_rel_err']:.0f}%)")
    scene = None
    for r in results:
        if r["scene"] != scene:
            scene = r["scene"]
            print(f"\n{scene}: {r['triangles']} triangles" + (f"; model {r['model']}" if r["model"] else ""))
            print("| config | build s | SAH cost | camera: n / m, n + m, ns/ray | random: n / m, n + m, ns/ray "
                  "| Mrays/s camera / random | same hits |")
            print("|---|---|---|---|---|---|---|")
        cells = []
        for k in ("camera", "random"):
            n, m_ = r[f"{k}_nodes"], r[f"{k}_tests"]
            cells.append(f"{n:.1f} / {m_:.2f}, {n + m_:.1f}, {r[f'{k}_ns_per_ray']:.0f}")
        same = "yes" if r["camera_same_hits"] and r["random_same_hits"] else "NO"
        print(f"| {r['config']} | {r['build_s']:.2f} | {r['sah_cost_wide']:.1f} | {cells[0]} | {cells[1]} | "
              f"{r['camera_mrays']:.2f} / {r['random_mrays']:.2f} | {same} |")
    for r in results:
        if r["config"].startswith("model:") and r["scene"] == results[0]["scene"]:
            print(f"fit per level, {r['config']}: {r['fit_levels']}")


if __name__ == "__main__":
    main()
