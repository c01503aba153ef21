"""``spacetrees bench``: build time, memory and ray throughput of every structure against Embree and Open3D.

For each scene the benchmark builds every registered structure (all but ``brute``) and the peers
(:mod:`spacetrees.peers`: Embree through ``embreex``, Open3D's ``RaycastingScene``), then traces the
*same* float32-rounded rays with all of them, in the same run, with the thread count stated per row:

* ``coherent``: the pinhole camera rays of ``Camera.default_for(scene, W, H)`` (1024x1024 by default);
* ``incoherent``: random rays, origins uniform in the scene bounds, directions uniform on the sphere;
* ``shadow``: from every camera hit point (offset off the surface) towards a point light above the
  scene, ``tmax = 1``: an any-hit (``occluded``) query.

Reported per scene x structure: build seconds (median of ``repeats`` builds when they are quick),
bytes per triangle, Mrays/s through the public API (``intersect`` / ``occluded``: validation and
result packaging included) and through the traversal kernel alone, mean nodes (or cells) visited and
primitive tests per ray (``stats=True`` on an evenly strided subset, so the timed runs carry no
counters), the cost-model estimate ``n*B + m*I`` with ``B`` and ``I`` fitted over every measured
row, ratios against Embree and Open3D, and agreement with Embree (hit/miss mismatches, relative
error of ``t``). Timings are medians of ``repeats`` runs after a warm-up; the first (compiling or
cache-loading) call of each structure is reported separately.

Results go to ``OUT/bench.json`` (machine description, configuration, every row, the cost model and
the bars of the project's issues), ``OUT/bench.png`` (Mrays/s per scene and structure) and a plain
text table on the terminal.
"""

from __future__ import annotations

import argparse
import datetime
import gc
import json
import os
import platform
import sys
import time
import traceback
import warnings
from pathlib import Path

import numpy as np

RAY_SETS = ("coherent", "incoherent", "shadow")
DEFAULT_SCENES = ("sphere", "stadium", "uniform", "soup", "meshes")
QUICK_SCENES = ("sphere:triangles=20000", "stadium:triangles=20000", "uniform:objects=512", "soup:triangles=20000")
MESH_EXTENSIONS = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")
WARMUP_RAYS = 1024

# The issues' bars that this benchmark measures: (id, description, numerator, denominator, scenes, ray sets,
# threshold on numerator/denominator rays/s or None when the ratio is only reported).
_THROUGHPUT_BARS = (
    ("bvh-vs-embree", "BVH closest hit >= 0.75x Embree", "bvh", "embree", ("sphere", "stadium"),
     ("coherent", "incoherent"), 0.75),
    ("grid-vs-bvh", "uniform grid within 1.5x of the BVH", "grid", "bvh", ("uniform",),
     ("coherent", "incoherent"), 1 / 1.5),
    ("nested-vs-grid", "nested grid >= 5x the uniform grid", "nested_grid", "grid", ("stadium",),
     ("coherent", "incoherent"), 5.0),
    ("kdtree-vs-bvh", "k-d tree within 1.3x of the BVH", "kdtree", "bvh", ("sphere", "meshes"),
     ("coherent", "incoherent"), 1 / 1.3),
    ("octree-vs-grid", "octree vs uniform grid (reported)", "octree", "grid", ("stadium",),
     ("coherent", "incoherent"), None),
)


# ---------------------------------------------------------------------------------------- configuration
def default_meshes_dir():
    """``$SPACETREES_MESHES``, else ``../shared/meshes`` next to the project root (or the working directory)."""
    env = os.environ.get("SPACETREES_MESHES")
    if env:
        return env
    root = Path(__file__).resolve().parents[2]
    if (root / "pyproject.toml").exists():
        return str((root / ".." / "shared" / "meshes").resolve())
    return str((Path.cwd() / ".." / "shared" / "meshes").resolve())


def _parse_value(text):
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def parse_scene_spec(spec):
    """``"sphere:triangles=20000:seed=1"`` -> ``("sphere", {"triangles": 20000, "seed": 1})``."""
    name, *params = spec.split(":")
    kwargs = {}
    for p in params:
        if "=" not in p:
            raise ValueError(f"scene parameter {p!r} of {spec!r} must look like key=value")
        key, value = p.split("=", 1)
        kwargs[key] = _parse_value(value)
    return name, kwargs


def _parse_limits(text):
    limits = {}
    for item in filter(None, (text or "").split(",")):
        if "=" not in item:
            raise ValueError(f"--max-triangles entries must look like structure=N, got {item!r}")
        key, value = item.split("=", 1)
        limits[key.strip()] = int(float(value))
    return limits


def resolve_scenes(specs, meshes_dir):
    """Expand scene specs into ``(label, family, loader, source)`` tuples.

    A spec is a built-in scene name with optional ``:key=value`` parameters, ``meshes`` (every mesh
    file in ``meshes_dir``, skipped when the folder is absent), the stem of a file in ``meshes_dir``
    (``bunny``), or a path to a mesh file.
    """
    from .demo import demo_scene, demo_scenes
    from .scene import load

    out, notes = [], []
    folder = Path(meshes_dir) if meshes_dir else None
    available = sorted(p for p in folder.iterdir() if p.suffix.lower() in MESH_EXTENSIONS) \
        if folder is not None and folder.is_dir() else []
    for spec in specs:
        name, kwargs = parse_scene_spec(spec)
        if name in demo_scenes():
            out.append((spec, name, (lambda n=name, k=kwargs: demo_scene(n, **k)), f"demo_scene({spec!r})"))
        elif name == "meshes":
            if not available:
                notes.append(f"real meshes skipped: no mesh files in {meshes_dir!r}")
            for p in available:
                out.append((p.stem, "meshes", (lambda p=p: load(p)), str(p)))
        elif any(p.stem == name for p in available):
            p = next(p for p in available if p.stem == name)
            out.append((p.stem, "meshes", (lambda p=p: load(p)), str(p)))
        elif Path(spec).suffix.lower() in MESH_EXTENSIONS:
            out.append((Path(spec).stem, "meshes", (lambda p=spec: load(p)), spec))
        else:
            raise ValueError(f"unknown scene {spec!r}: not a built-in scene ({', '.join(demo_scenes())}), "
                             f"'meshes', a mesh in {meshes_dir!r} or a mesh file")
    seen, unique = set(), []
    for item in out:
        if item[0] not in seen:
            seen.add(item[0])
            unique.append(item)
    return unique, notes


def make_config(**overrides):
    """The benchmark configuration (a dict) with the defaults of ``spacetrees bench``."""
    config = {
        "scenes": list(DEFAULT_SCENES), "structures": None, "peers": ["embree", "open3d"], "threads": 2,
        "repeats": 3, "camera": (1024, 1024), "random_rays": 1_000_000, "stats_rays": 65536,
        "shadows": True, "seed": 0, "meshes": default_meshes_dir(), "out": "bench-results",
        "max_build_seconds": 120.0, "max_query_seconds": 60.0, "max_triangles": {},
        "embree_processes": True, "plot": True, "progress": True, "quick": False,
    }
    unknown = set(overrides) - set(config)
    if unknown:
        raise ValueError(f"unknown bench option(s): {', '.join(sorted(unknown))}")
    config.update(overrides)
    return config


# ---------------------------------------------------------------------------------------- rays
def camera_rays(scene, width, height):
    """Float32-rounded pinhole rays of ``Camera.default_for(scene, width, height)``."""
    from .camera import Camera

    O, D = Camera.default_for(scene, width, height).rays()
    return O.astype(np.float32), D.astype(np.float32)


def random_rays(scene, n, seed):
    """``n`` float32 rays: origins uniform in the scene bounds, directions uniform on the unit sphere."""
    rng = np.random.default_rng(seed)
    lo, hi = scene.bounds
    O = rng.uniform(lo, hi, (n, 3))
    D = rng.normal(size=(n, 3))
    D /= np.maximum(np.linalg.norm(D, axis=1, keepdims=True), 1e-300)
    return O.astype(np.float32), D.astype(np.float32)


def shadow_rays(scene, O, D, t, prim):
    """Rays from the hit points of ``(O, D)`` towards a point light above the scene, to be traced with ``tmax=1``.

    Origins are moved off the surface by ``1e-4`` of the scene diagonal along the normal facing the
    camera, so that no structure (or peer) finds the surface it starts on.
    """
    hit = prim >= 0
    lo, hi = scene.bounds
    diag = float(np.linalg.norm(hi - lo)) or 1.0
    light = (lo + hi) / 2 + np.array([0.3, -0.4, 1.0]) * diag
    p = O[hit].astype(np.float64) + t[hit, None] * D[hit].astype(np.float64)
    n = scene.normals()[prim[hit]]
    n *= -np.sign(np.einsum("ij,ij->i", n, D[hit].astype(np.float64)))[:, None]
    origins = p + n * (1e-4 * diag)
    return origins.astype(np.float32), (light - origins).astype(np.float32)


def strided(n, k):
    """Indices of an evenly strided subset of ``min(n, k)`` of ``range(n)`` (spread over the whole image)."""
    if n <= k:
        return np.arange(n)
    return (np.arange(k) * (n / k)).astype(np.int64)


# ---------------------------------------------------------------------------------------- measurements
def _median(xs):
    return float(np.median(xs)) if len(xs) else None


def _timed(fn, repeats, warmup=1):
    """Run ``fn`` ``warmup`` times untimed, then ``repeats`` times; return the first result and the
    list of seconds of the timed runs.

    The untimed full-size run lets the allocator settle: glibc serves the first large output arrays
    of a process from fresh ``mmap`` pages (page faults on every first touch) and only raises its
    mmap threshold after freeing them, so the first one or two calls of any peer are slower than
    its steady state. Every peer is timed the same way.
    """
    first, seconds = None, []
    for _ in range(warmup):
        first = fn()
    for k in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        seconds.append(time.perf_counter() - t0)
        if first is None:
            first = out
        del out
    return first, seconds


def agreement(t, prim, t_ref, prim_ref, reference):
    """Hit/miss mismatches and relative ``t`` error of closest hits against a reference."""
    hit, href = prim >= 0, prim_ref >= 0
    both = hit & href
    mism = int(np.count_nonzero(hit != href))
    out = {"reference": reference, "rays": int(len(prim)), "hit_mismatches": mism,
           "hit_mismatch_fraction": mism / max(1, len(prim)), "only_here": int(np.count_nonzero(hit & ~href)),
           "only_reference": int(np.count_nonzero(~hit & href))}
    if both.any():
        rel = np.abs(t[both] - t_ref[both]) / np.maximum(np.abs(t_ref[both]), 1e-30)
        out.update(t_rel_err_median=float(np.median(rel)), t_rel_err_max=float(rel.max()),
                   **{"t_rel_err_over_1e-3": int(np.count_nonzero(rel > 1e-3))},
                   prim_differs_fraction=float(np.mean(prim[both] != prim_ref[both])))
    else:
        out.update(t_rel_err_median=None, t_rel_err_max=None, **{"t_rel_err_over_1e-3": 0}, prim_differs_fraction=None)
    return out


def occlusion_agreement(occ, occ_ref, reference):
    mism = int(np.count_nonzero(occ != occ_ref))
    return {"reference": reference, "rays": int(len(occ)), "hit_mismatches": mism,
            "hit_mismatch_fraction": mism / max(1, len(occ)), "only_here": int(np.count_nonzero(occ & ~occ_ref)),
            "only_reference": int(np.count_nonzero(~occ & occ_ref))}


def _rate(n, seconds):
    return n / seconds / 1e6 if seconds else None


def fit_cost_model(samples):
    """Fit ``seconds_per_ray ~ B * nodes + I * tests`` by relative least squares, with ``B, I >= 0``.

    Parameters
    ----------
    samples : sequence of (nodes, tests, seconds_per_ray)

    Returns
    -------
    dict or None
        ``B_ns, I_ns`` (nanoseconds per node visit / primitive test), the rows used, and the median and
        largest relative error of the model over those rows; None with fewer than 2 usable rows.
    """
    s = np.array([x for x in samples if x[2] and x[2] > 0 and (x[0] > 0 or x[1] > 0)], dtype=np.float64)
    if len(s) < 2:
        return None
    X, y = s[:, :2], s[:, 2]
    A = X / y[:, None]  # relative residuals: (X b - y) / y
    best = None
    candidates = []
    coef, *_ = np.linalg.lstsq(A, np.ones(len(y)), rcond=None)
    if np.all(coef >= 0):
        candidates.append(coef)
    for j in range(2):  # one coefficient forced to zero
        a = A[:, j]
        if np.dot(a, a) > 0:
            c = np.zeros(2)
            c[j] = max(np.dot(a, np.ones(len(y))) / np.dot(a, a), 0.0)
            candidates.append(c)
    for c in candidates:
        err = float(np.sum((A @ c - 1.0) ** 2))
        if best is None or err < best[0]:
            best = (err, c)
    c = best[1]
    rel = np.abs(X @ c - y) / y
    return {"B_ns": float(c[0] * 1e9), "I_ns": float(c[1] * 1e9), "rows": int(len(y)),
            "median_rel_err": float(np.median(rel)), "max_rel_err": float(rel.max()),
            "fit": "relative least squares, B, I >= 0, over closest-hit rows of the spacetrees structures"}


# ---------------------------------------------------------------------------------------- machine
def machine_info(threads):
    """CPU, cores, library versions and thread settings of this run."""
    import numba

    info = {"python": platform.python_version(), "platform": platform.platform(),
            "cpu": platform.processor() or platform.machine(), "cores": os.cpu_count()}
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
        with open("/proc/meminfo") as fh:
            info["memory_gib"] = round(int(fh.readline().split()[1]) / 2**20, 1)
    except OSError:
        pass
    try:
        info["cores_available"] = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        info["cores_available"] = os.cpu_count()
    from . import __version__

    info.update(spacetrees=__version__, numpy=np.__version__, numba=numba.__version__,
                numba_num_threads=numba.config.NUMBA_NUM_THREADS, threads=threads)
    try:
        info["numba_threading_layer"] = numba.threading_layer()
    except ValueError:
        info["numba_threading_layer"] = None
    from importlib.metadata import PackageNotFoundError, version

    for pkg in ("embreex", "open3d", "trimesh"):
        try:
            info[pkg] = version(pkg)
        except PackageNotFoundError:
            info[pkg] = None
    try:
        import subprocess

        root = Path(__file__).resolve().parents[2]
        info["git_commit"] = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                                            text=True, timeout=10).stdout.strip() or None
    except Exception:  # pragma: no cover
        info["git_commit"] = None
    return info


# ---------------------------------------------------------------------------------------- the run
class _Progress:
    """A tqdm bar on a terminal; plain time-stamped lines on stderr otherwise (logs, CI)."""

    def __init__(self, enabled, total):
        self.bar = None
        self.lines = enabled and not sys.stderr.isatty()
        self.t0 = time.perf_counter()
        if enabled and not self.lines:
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=total, file=sys.stderr, unit="step", dynamic_ncols=True)
            except ImportError:  # pragma: no cover
                self.lines = True

    def _line(self, text):
        if self.lines and text:
            print(f"[{time.perf_counter() - self.t0:7.1f} s] {text}", file=sys.stderr, flush=True)

    def step(self, text=None, n=1):
        self._line(text)
        if self.bar is not None:
            if text:
                self.bar.set_description(text)
            self.bar.update(n)

    def say(self, text):
        self._line(text)
        if self.bar is not None:
            self.bar.set_description(text)

    def add(self, n):
        if self.bar is not None:
            self.bar.total += n
            self.bar.refresh()

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _effective_threads(threads):
    import numba

    return int(min(threads, numba.config.NUMBA_NUM_THREADS))


def _structure_names(config):
    from .accel import structures

    names = [s for s in structures() if s != "brute"]
    if config["structures"]:
        wanted = list(config["structures"])
        unknown = [s for s in wanted if s not in structures()]
        if unknown:
            raise ValueError(f"unknown structure(s) {', '.join(unknown)}; registered: {', '.join(names)}")
        names = wanted
    return names


def run(config):
    """Run the benchmark described by ``config`` (see :func:`make_config`); returns the results dict."""
    from . import _config
    from .accel import build, structure_class
    from .demo import demo_scene
    from . import peers as peer_mod

    threads = _effective_threads(int(config["threads"]))
    repeats = max(1, int(config["repeats"]))
    names = _structure_names(config)
    scene_specs, notes = resolve_scenes(config["scenes"], config["meshes"])
    limits = dict(config["max_triangles"])
    for name in names:
        hint = getattr(structure_class(name), "BENCH_MAX_TRIANGLES", None)
        if hint is not None and name not in limits:
            limits[name] = int(hint)

    progress = _Progress(config["progress"], total=len(names) + len(scene_specs) * (1 + len(names)))
    # ---- load the scenes (smallest first, so that a structure too slow to build on one is skipped on larger ones)
    scenes = []
    for label, family, loader, source in scene_specs:
        progress.say(f"loading {label}")
        scenes.append((label, family, loader(), source))
    scenes.sort(key=lambda s: s[2].n_triangles)

    # ---- peers
    peer_objs = {}
    for p in config["peers"]:
        obj = peer_mod.peer(p)
        peer_objs[p] = obj
        if not obj.available:
            notes.append(f"{p} unavailable: {obj.reason}")

    # ---- first calls (Numba compilation or cache loading), once per structure, on a tiny scene
    first_call = {}
    tiny = demo_scene("cornell")
    To, Td = camera_rays(tiny, 16, 16)
    for name in names:
        progress.step(f"first call {name}")
        try:
            with _threads(_config, threads):
                t0 = time.perf_counter()
                acc = build(tiny, name)
                tb = time.perf_counter() - t0
            t0 = time.perf_counter()
            acc.intersect(To.astype(np.float64), Td.astype(np.float64), threads=threads)
            ti = time.perf_counter() - t0
            t0 = time.perf_counter()
            acc.occluded(To.astype(np.float64), Td.astype(np.float64), 0.0, 1.0, threads=threads)
            to = time.perf_counter() - t0
            acc.intersect(To.astype(np.float64), Td.astype(np.float64), stats=True, threads=threads)
            first_call[name] = {"build_seconds": tb, "intersect_seconds": ti, "occluded_seconds": to}
        except Exception as exc:
            first_call[name] = {"error": f"{type(exc).__name__}: {exc}"}
            traceback.print_exc()

    rows, scene_rows = [], []
    slow_build = {}  # structure -> (triangles, seconds, scene) of a build over the limit
    for label, family, scene, source in scenes:
        m = scene.n_triangles
        progress.say(f"{label}: rays and peers")
        Oc, Dc = camera_rays(scene, *config["camera"])
        Oi, Di = random_rays(scene, int(config["random_rays"]), int(config["seed"]))
        sets = {"coherent": (Oc, Dc, None), "incoherent": (Oi, Di, None)}
        srow = {"scene": label, "family": family, "source": source, "triangles": int(m),
                "bounds": scene.bounds.tolist(), "rays": {}}
        tris32 = np.ascontiguousarray(scene.triangles.astype(np.float32))

        # references for shadow rays: Embree's camera hits when available, else a BVH's
        ref = {}
        emb = peer_objs.get("embree")
        peer_rows = {}
        if emb is not None and emb.available:
            peer_rows["embree"] = _measure_embree(emb, tris32, sets, repeats, threads, ref, config)
        if config["shadows"]:
            if "embree" in ref:
                t, prim = ref["embree"]["coherent"]
                srow["shadow_rays_from"] = "embree"
            else:
                with _threads(_config, threads):
                    bvh = build(scene, "bvh")
                h = bvh.intersect(Oc.astype(np.float64), Dc.astype(np.float64), threads=threads)
                t, prim = h.t, h.prim
                srow["shadow_rays_from"] = "bvh"
                del bvh, h
            Os, Ds = shadow_rays(scene, Oc, Dc, t, prim)
            sets["shadow"] = (Os, Ds, np.ones(len(Os), np.float32))
            if "embree" in peer_rows:
                _measure_embree_shadow(emb, peer_rows["embree"], sets["shadow"], repeats, ref)
        if "embree" in peer_rows and config["embree_processes"] and threads > 1:
            progress.say(f"{label}: embree x{threads} processes")
            _measure_embree_processes(peer_rows["embree"], tris32, sets, threads, repeats)
        for name in ("embree", "open3d"):
            if name not in peer_objs:
                continue
            obj = peer_objs[name]
            if not obj.available:
                peer_rows[name] = _row(label, m, name, "peer", f"unavailable: {obj.reason}", threads)
            elif name == "open3d":
                peer_rows[name] = _measure_open3d(obj, scene, sets, repeats, threads, ref)
        srow["rays"] = {k: int(len(v[0])) for k, v in sets.items()}
        scene_rows.append(srow)
        ref_name = "embree" if "embree" in ref else None
        if ref_name and "open3d" in peer_rows and peer_rows["open3d"]["status"] == "ok":
            _agree_row(peer_rows["open3d"], ref, ref_name, sets)
        for r in peer_rows.values():
            r.pop("_results", None)
            r["scene"] = label
        rows.extend(peer_rows[k] for k in ("embree", "open3d") if k in peer_rows)
        progress.step(f"{label}: peers done")

        for name in names:
            progress.say(f"{label}: {name}")
            row = _row(label, m, name, "spacetrees", "ok", threads)
            if name in limits and m > limits[name]:
                row["status"] = f"skipped ({m} triangles > limit {limits[name]} for {name})"
            elif name in slow_build and m >= slow_build[name][0]:
                tb, sec, where = slow_build[name]
                row["status"] = (f"skipped (build took {sec:.0f} s on {where} ({tb} triangles) > "
                                 f"--max-build-seconds {config['max_build_seconds']:g})")
            elif "error" in first_call.get(name, {}):
                row["status"] = f"error: {first_call[name]['error']}"
            else:
                try:
                    _measure_structure(row, name, scene, sets, repeats, threads, config, ref, ref_name,
                                       lambda text, label=label, name=name: progress.say(f"{label}: {name} {text}"))
                except Exception as exc:
                    row["status"] = f"error: {type(exc).__name__}: {exc}"
                    traceback.print_exc()
                if row["build_seconds"] is not None and row["build_seconds"] > config["max_build_seconds"]:
                    slow_build[name] = (m, row["build_seconds"], label)
            _ratios(row, peer_rows)
            rows.append(row)
            gc.collect()
            progress.step(f"{label}: {name} {_status_line(row)}")
        del sets, ref, tris32
        gc.collect()
        if config.get("out"):  # partial results, in case a long run is interrupted
            try:
                Path(config["out"]).mkdir(parents=True, exist_ok=True)
                with open(Path(config["out"]) / "bench.partial.json", "w") as fh:
                    json.dump({"scenes": scene_rows, "rows": rows, "first_call": first_call}, fh, indent=1,
                              default=_json_default)
            except OSError:
                pass
    progress.close()

    model = _apply_cost_model(rows)
    results = {
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "config": _jsonable_config(config, threads, repeats),
        "machine": machine_info(threads),
        "first_call": first_call,
        "scenes": scene_rows,
        "rows": rows,
        "cost_model": model,
        "bars": bars(rows, scene_rows),
        "notes": notes + _standard_notes(config, threads),
    }
    return results


def _status_line(row):
    return row["status"] + "".join(f", {k} {e['mrays_per_s']:.2f} Mrays/s" for k, e in row["rays"].items()
                                   if e.get("mrays_per_s"))


class _threads:
    """Set the Numba thread count for a block (structure builds)."""

    def __init__(self, cfg, n):
        self.cfg, self.n = cfg, n

    def __enter__(self):
        self.previous = self.cfg.set_threads(self.n)

    def __exit__(self, *exc):
        self.cfg.set_threads(self.previous)


def _row(scene, m, structure, kind, status, threads):
    return {"scene": scene, "triangles": int(m), "structure": structure, "kind": kind, "status": status,
            "threads": threads, "build_seconds": None, "build_seconds_all": [], "build_ratio_vs_embree": None,
            "nbytes": None, "bytes_per_triangle": None, "info": {}, "rays": {}}


def _ray_entry(query, n, seconds):
    return {"query": query, "n": int(n), "seconds": _median(seconds), "seconds_all": seconds,
            "mrays_per_s": _rate(n, _median(seconds))}


def _measure_embree(emb, tris32, sets, repeats, threads, ref, config):
    row = _row(None, len(tris32), "embree", "peer", "ok", 1)
    row["version"] = emb.version
    seconds = []
    for k in range(repeats):
        seconds.append(emb.build(tris32))
        if seconds[-1] > 2.0:
            break
    row["build_seconds"], row["build_seconds_all"] = _median(seconds), seconds
    row["build_threads"] = "Embree's own TBB pool (all cores)"
    ref["embree"] = {}
    for name, (O, D, _) in sets.items():
        emb.closest(O[:256], D[:256])
        (t, prim), secs = _timed(lambda: emb.closest(O, D), repeats)
        e = _ray_entry("closest", len(O), secs)
        e["mrays_per_s_1thread"] = e["mrays_per_s"]
        e["hit_fraction"] = float(np.mean(prim >= 0))
        if threads > 1:
            py = [emb.closest_threads(O, D, threads) for _ in range(repeats)]
            e["mrays_per_s_python_threads"] = _rate(len(O), _median(py))
            e["python_threads"] = threads
        e["basis"] = "1 thread"
        row["rays"][name] = e
        ref["embree"][name] = (t, prim)
    return row


def _measure_embree_shadow(emb, row, shadow, repeats, ref):
    O, D, T = shadow
    emb.occluded(O[:256], D[:256], T[:256])
    occ, secs = _timed(lambda: emb.occluded(O, D, T), repeats)
    e = _ray_entry("occluded", len(O), secs)
    e["mrays_per_s_1thread"] = e["mrays_per_s"]
    e["hit_fraction"] = float(np.mean(occ))
    e["basis"] = "1 thread"
    row["rays"]["shadow"] = e
    ref["embree"]["shadow"] = occ


def _measure_embree_processes(row, tris32, sets, threads, repeats):
    from .peers import embree_multiprocess

    try:
        walls = embree_multiprocess(tris32, {k: v for k, v in sets.items()}, threads, repeats)
    except Exception as exc:
        row["processes_error"] = f"{type(exc).__name__}: {exc}"
        return
    for name, secs in walls.items():
        e = row["rays"].get(name)
        if e is None:
            continue
        e["mrays_per_s_processes"] = _rate(e["n"], _median(secs))
        e["seconds_processes_all"] = secs
        e["processes"] = threads
        # Embree's best with at most `threads` cores: the multi-process figure unless one thread was faster
        # (tiny ray sets, where starting the processes together costs more than the work)
        if e["mrays_per_s_processes"] > e["mrays_per_s_1thread"]:
            e["mrays_per_s"] = e["mrays_per_s_processes"]
            e["seconds"] = _median(secs)
            e["basis"] = f"{threads} processes"
    row["threads"] = threads


def _measure_open3d(o3d_peer, scene, sets, repeats, threads, ref):
    row = _row(None, scene.n_triangles, "open3d", "peer", "ok", threads)
    row["version"] = o3d_peer.version
    v32, f = scene.vertices.astype(np.float32), scene.faces
    seconds = []
    for _ in range(repeats):
        seconds.append(o3d_peer.build(v32, f, threads))
        if seconds[-1] > 2.0:
            break
    row["build_seconds"], row["build_seconds_all"] = _median(seconds), seconds
    row["build_threads"] = threads
    row["_results"] = {}
    for name, (O, D, T) in sets.items():
        R = o3d_peer.rays(O, D)
        if T is None:
            o3d_peer.closest(o3d_peer.rays(O[:256], D[:256]))
            (t, prim), secs = _timed(lambda: o3d_peer.closest(R), repeats)
            e = _ray_entry("closest", len(O), secs)
            e["hit_fraction"] = float(np.mean(prim >= 0))
            row["_results"][name] = (t, prim)
        else:
            o3d_peer.occluded(o3d_peer.rays(O[:256], D[:256]), 1.0)
            occ, secs = _timed(lambda: o3d_peer.occluded(R, 1.0), repeats)
            e = _ray_entry("occluded", len(O), secs)
            e["hit_fraction"] = float(np.mean(occ))
            row["_results"][name] = occ
        row["rays"][name] = e
    return row


def _agree_row(row, ref, ref_name, sets):
    for name in sets:
        mine, theirs = row["_results"].get(name), ref[ref_name].get(name)
        if mine is None or theirs is None:
            continue
        if name == "shadow":
            row["rays"][name]["agreement"] = occlusion_agreement(mine, theirs, ref_name)
        else:
            row["rays"][name]["agreement"] = agreement(*mine, *theirs, ref_name)


def _measure_structure(row, name, scene, sets, repeats, threads, config, ref, ref_name, say=lambda text: None):
    from . import _config
    from ._kernels.rays import prepare_rays
    from .accel import build

    probes = _probe_build(name, scene, threads, float(config["max_build_seconds"]))
    if probes:
        row["build_probes"] = probes
        if probes[-1].get("skip"):
            row["status"] = probes[-1]["skip"]
            return
    seconds, acc = [], None
    for k in range(repeats):
        acc = None
        gc.collect()
        with _threads(_config, threads):
            acc = build(scene, name)
        seconds.append(acc.build_seconds)
        if sum(seconds) > 2.0:
            break
    info = acc.info()
    row.update(build_seconds=_median(seconds), build_seconds_all=seconds, nbytes=int(acc.nbytes),
               bytes_per_triangle=acc.nbytes / max(1, scene.n_triangles), build_threads=threads,
               info={k: v for k, v in info.items() if k not in ("structure", "triangles", "build_seconds")})
    limit = float(config["max_query_seconds"])
    for set_name, (O32, D32, T32) in sets.items():
        say(f"{set_name} rays (built in {row['build_seconds']:.2f} s)")
        O, D = O32.astype(np.float64), D32.astype(np.float64)
        occl = T32 is not None
        n = len(O)
        w = strided(n, WARMUP_RAYS)
        for _ in range(2):  # the first call also computes per-structure caches (normals) and touches the layout
            t0 = time.perf_counter()
            if occl:
                acc.occluded(O[w], D[w], 0.0, 1.0, threads=threads)
            else:
                acc.intersect(O[w], D[w], threads=threads)
        per_ray = max((time.perf_counter() - t0) / max(1, len(w)), 1e-12)
        e = {"query": "occluded" if occl else "closest", "n": int(n), "estimated_seconds": per_ray * n}
        row["rays"][set_name] = e
        # counters on an evenly strided subset (smaller when the structure is very slow on this scene)
        sub = strided(n, min(int(config["stats_rays"]), max(WARMUP_RAYS, int(limit / 6 / per_ray))))
        t_stats = time.perf_counter()
        if occl:
            _, st = acc.occluded(O[sub], D[sub], 0.0, 1.0, stats=True, threads=threads)
        else:
            _, st = acc.intersect(O[sub], D[sub], stats=True, threads=threads)
        summary = st.summary()
        e.update(stats_rays=int(len(sub)), nodes_per_ray=summary["nodes"], tests_per_ray=summary["tests"],
                 mailbox_skips_per_ray=summary["mailbox_skips"])
        del st
        # the counter run saw many more rays than the warm-up (whose time is mostly the fixed cost of a call):
        # a better estimate of the cost per ray
        per_ray = max((time.perf_counter() - t_stats) / max(1, len(sub)), 1e-12) if len(sub) >= 8 * len(w) else \
            max(per_ray, (time.perf_counter() - t_stats) / max(1, len(sub)))
        if limit <= 0:
            e["status"] = "skipped (--max-query-seconds 0)"
            continue
        # timed runs (public API, then the kernel alone) within about `limit` seconds in all: all the rays when a
        # run fits in a quarter of it, else an evenly strided subset that does (reported as such)
        timed = strided(n, max(WARMUP_RAYS, int(limit / 4 / per_ray))) if per_ray * n * 4 > limit else None
        if timed is not None and len(timed) >= n:
            timed = None
        if timed is not None:
            O, D = np.ascontiguousarray(O[timed]), np.ascontiguousarray(D[timed])
            e["timed_rays"] = int(len(O))
            e["subset"] = (f"timed on {len(O)} strided rays of {n} (a full run was estimated at "
                           f"{per_ray * n:.0f} s, over a quarter of --max-query-seconds {limit:g})")
        m = len(O)
        reps = max(1, min(repeats, int(limit / 2.5 / (per_ray * m))))
        if occl:
            result, secs = _timed(lambda: acc.occluded(O, D, 0.0, 1.0, threads=threads), reps)
            e["hit_fraction"] = float(np.mean(result))
        else:
            result, secs = _timed(lambda: acc.intersect(O, D, threads=threads), reps)
            e["hit_fraction"] = float(np.mean(result.prim >= 0))
        e.update(seconds=_median(secs), seconds_all=secs, mrays_per_s=_rate(m, _median(secs)))
        # the traversal kernel alone: rays validated beforehand, no result packaging
        P = prepare_rays(O, D, 0.0, 1.0 if occl else np.inf)
        none = np.zeros((0, 3), np.int64)
        if occl:
            out_p = np.full(m, -1, np.int64)

            def kern():
                out_p.fill(-1)
                acc._run(acc.kernels.any_hit, threads, *P[:4], out_p, none)
        else:
            bufs = (np.empty(m), np.empty(m, np.int64), np.empty(m), np.empty(m))

            def kern():
                acc._run(acc.kernels.closest, threads, *P[:4], *bufs, none)
        _, ksecs = _timed(kern, reps)
        e.update(kernel_seconds=_median(ksecs), kernel_seconds_all=ksecs, kernel_mrays_per_s=_rate(m, _median(ksecs)))
        del P
        # agreement with the reference peer (on the timed rays)
        if ref_name is not None and set_name in ref.get(ref_name, {}):
            theirs = ref[ref_name][set_name]
            if occl:
                theirs = theirs if timed is None else theirs[timed]
                e["agreement"] = occlusion_agreement(result, theirs, ref_name)
            else:
                t_ref, p_ref = theirs if timed is None else (theirs[0][timed], theirs[1][timed])
                e["agreement"] = agreement(result.t, result.prim, t_ref, p_ref, ref_name)
        del result
    del acc


PROBE_MIN_TRIANGLES = 2000
PROBE_EXPONENT = 1.5


def _probe_build(name, scene, threads, limit):
    """Guard against builds far over ``limit`` seconds, which cannot be interrupted once started.

    Builds on strided samples of 1/64 and 1/8 of the triangles (those of at least
    ``PROBE_MIN_TRIANGLES``) and extrapolates ``t * (m / m_sample) ** PROBE_EXPONENT`` (a
    conservative, super-linear growth); returns the probes, the last with a ``skip`` reason when the
    full build is predicted over ``limit``.
    """
    from . import _config
    from .accel import build
    from .scene import Scene

    m = scene.n_triangles
    probes = []
    for div in (64, 8):
        k = m // div
        if k < PROBE_MIN_TRIANGLES:
            continue
        idx = strided(m, k)
        sample = Scene(scene.vertices, scene.faces[idx], scene.geom[idx])
        with _threads(_config, threads):
            acc = build(sample, name)
        t = acc.build_seconds
        del acc
        predicted = t * (m / k) ** PROBE_EXPONENT
        probe = {"triangles": int(k), "seconds": t, "predicted_seconds": predicted}
        probes.append(probe)
        if predicted > limit:
            probe["skip"] = (f"skipped (build predicted at {predicted:.0f} s from {t:.1f} s on {k} sampled triangles "
                             f"> --max-build-seconds {limit:g})")
            break
    return probes


def _ratios(row, peer_rows):
    for peer_name, pr in peer_rows.items():
        if pr.get("status") != "ok":
            continue
        if peer_name == "embree" and row["build_seconds"] and pr.get("build_seconds"):
            row["build_ratio_vs_embree"] = row["build_seconds"] / pr["build_seconds"]
        for set_name, e in row["rays"].items():
            pe = pr["rays"].get(set_name)
            if e.get("mrays_per_s") and pe and pe.get("mrays_per_s"):
                e[f"ratio_vs_{peer_name}"] = e["mrays_per_s"] / pe["mrays_per_s"]
                if e.get("kernel_mrays_per_s"):
                    e[f"kernel_ratio_vs_{peer_name}"] = e["kernel_mrays_per_s"] / pe["mrays_per_s"]


def _apply_cost_model(rows):
    samples, entries = [], []
    for r in rows:
        if r["kind"] != "spacetrees":
            continue
        for e in r["rays"].values():
            if e.get("query") == "closest" and e.get("kernel_seconds") and e.get("nodes_per_ray") is not None:
                samples.append((e["nodes_per_ray"], e["tests_per_ray"], e["kernel_seconds"] / e.get("timed_rays", e["n"])))
                entries.append(e)
    model = fit_cost_model(samples)
    for r in rows:
        for e in r["rays"].values():
            if e.get("kernel_seconds") and e.get("n"):
                e["measured_ns_per_ray"] = e["kernel_seconds"] / e.get("timed_rays", e["n"]) * 1e9
            if model and e.get("nodes_per_ray") is not None:
                e["model_ns_per_ray"] = e["nodes_per_ray"] * model["B_ns"] + e["tests_per_ray"] * model["I_ns"]
    if model:
        model["time"] = "kernel seconds per ray (wall, all threads), closest hit"
    return model


def bars(rows, scene_rows):
    """Evaluate the issues' performance bars on the measured rows (``n/a`` where a side is missing)."""
    family = {s["scene"]: s["family"] for s in scene_rows}
    by = {(r["scene"], r["structure"]): r for r in rows}
    out = []
    for bar_id, text, num, den, scenes, sets, threshold in _THROUGHPUT_BARS:
        for label in [s["scene"] for s in scene_rows]:
            fam = family[label]
            base = label.split(":")[0]
            if fam not in scenes and base not in scenes:
                continue
            for set_name in sets:
                a, b = by.get((label, num)), by.get((label, den))
                item = {"bar": bar_id, "text": text, "scene": label, "rays": set_name, "threshold": threshold}
                ea = a["rays"].get(set_name, {}) if a and a["status"] == "ok" else {}
                eb = b["rays"].get(set_name, {}) if b and b["status"] == "ok" else {}
                if ea.get("mrays_per_s") and eb.get("mrays_per_s"):
                    item["ratio"] = ea["mrays_per_s"] / eb["mrays_per_s"]
                    item["met"] = None if threshold is None else bool(item["ratio"] >= threshold)
                    if ea.get("kernel_mrays_per_s") and num != "embree" and den == "embree":
                        item["kernel_ratio"] = ea["kernel_mrays_per_s"] / eb["mrays_per_s"]
                else:
                    missing = [n for n, r, e in ((num, a, ea), (den, b, eb)) if not e.get("mrays_per_s")]
                    item["ratio"], item["met"] = None, None
                    item["missing"] = ", ".join(
                        f"{n}: {by[(label, n)]['status'] if (label, n) in by else 'not measured'}" for n in missing)
                out.append(item)
    for label in [s["scene"] for s in scene_rows]:
        if family[label] not in ("sphere", "stadium") and label.split(":")[0] not in ("sphere", "stadium"):
            continue
        a, b = by.get((label, "bvh")), by.get((label, "embree"))
        item = {"bar": "bvh-build", "text": "BVH build time <= 2x Embree's (its commit)", "scene": label,
                "rays": None, "threshold": 2.0}
        if a and b and a.get("build_seconds") and b.get("build_seconds"):
            item["ratio"] = a["build_seconds"] / b["build_seconds"]
            item["met"] = bool(item["ratio"] <= 2.0)
            item["sah_cost"] = a["info"].get("sah_cost")
        else:
            item["ratio"], item["met"] = None, None
        out.append(item)
    return out


def _standard_notes(config, threads):
    notes = [
        f"spacetrees structures run their queries with {threads} Numba threads (numba.set_num_threads via threads=); "
        "builds run with the same setting (the BVH builder is serial).",
        "Mrays/s is the public API (intersect/occluded: ray validation and result packaging included); "
        "'kernel' Mrays/s is the traversal kernel alone on pre-validated rays.",
        "embreex's EmbreeScene.run holds the GIL (2 Python threads give no speed-up): Embree's multi-core figure "
        f"is {threads} processes, each with its own scene and an equal share of the rays, started together; "
        "ratios against Embree use that figure (its 1-thread figure is in the JSON). Embree builds with its own "
        "TBB pool on all cores.",
        "Open3D RaycastingScene runs with nthreads=threads for build and queries.",
        "All rays are rounded to float32 and given identically to every structure and peer; structures store "
        "float32 triangles (dtype='float32').",
    ]
    if not config["embree_processes"] or threads == 1:
        notes[2] = "Embree runs in 1 thread (embreex holds the GIL; --no-embree-processes): ratios use that figure."
    return notes


def _jsonable_config(config, threads, repeats):
    c = dict(config)
    c["camera"] = list(config["camera"])
    c["threads"] = threads
    c["repeats"] = repeats
    return c


# ---------------------------------------------------------------------------------------- output
def _fmt(x, spec=".2f", none="-"):
    if x is None:
        return none
    if isinstance(x, str):
        return x
    return format(x, spec)


def _table(header, body):
    widths = [max(len(str(h)), *(len(str(r[k])) for r in body)) if body else len(str(h)) for k, h in enumerate(header)]
    lines = ["  ".join(str(h).rjust(w) if k > 2 else str(h).ljust(w) for k, (h, w) in enumerate(zip(header, widths)))]
    lines.append("  ".join("-" * w for w in widths))
    for r in body:
        lines.append("  ".join(str(c).rjust(w) if k > 2 else str(c).ljust(w) for k, (c, w) in enumerate(zip(r, widths))))
    return "\n".join(lines)


def format_report(results):
    """The plain-text tables of a results dict."""
    m = results["machine"]
    out = [f"spacetrees bench: {m.get('cpu')} ({m.get('cores_available')} cores), numba {m.get('numba')} "
           f"[{m.get('numba_threading_layer')}], numpy {m.get('numpy')}, embreex {m.get('embreex')}, "
           f"open3d {m.get('open3d')}; threads={results['config']['threads']}, repeats={results['config']['repeats']}"]
    for s in results["scenes"]:
        out.append(f"  scene {s['scene']}: {s['triangles']} triangles, rays " +
                   ", ".join(f"{k} {v}" for k, v in s["rays"].items()))
    header = ["scene", "structure", "thr", "tris", "build s", "xEmb", "B/tri",
              "coh Mr/s", "xEmb", "xO3D", "inc Mr/s", "xEmb", "xO3D", "shd Mr/s", "xEmb", "notes"]
    body = []
    for r in results["rows"]:
        R = r["rays"]

        def g(s, key, spec=".2f"):
            e = R.get(s, {})
            return _fmt(e.get(key), spec) + ("*" if "subset" in e else "") if "status" not in e else "skip"

        note = r["status"] if r["status"] != "ok" else ""
        if r["structure"] == "embree" and r["status"] == "ok":
            sets = [s for s in RAY_SETS if s in R]
            note = "basis " + "/".join(R[s].get("basis", "-").replace(" thread", "t").replace(" processes", "p")
                                       for s in sets)
            note += "; 1 thread " + "/".join(_fmt(R[s].get("mrays_per_s_1thread")) for s in sets)
            if any(R[s].get("mrays_per_s_python_threads") for s in sets):
                note += "; 2 py threads " + "/".join(_fmt(R[s].get("mrays_per_s_python_threads")) for s in sets)
            if results["rows"] and r.get("processes_error"):
                note += f"; processes failed: {r['processes_error']}"
        elif r["info"].get("sah_cost") is not None:
            note = (note + " " if note else "") + f"SAH cost {r['info']['sah_cost']:.1f}"
        skipped = [f"{s}: {R[s]['status']}" for s in RAY_SETS if "status" in R.get(s, {})]
        if skipped:
            note = "; ".join(([note] if note else []) + skipped)
        body.append([r["scene"], r["structure"], r["threads"], r["triangles"], _fmt(r["build_seconds"], ".3f"),
                     _fmt(r["build_ratio_vs_embree"]), _fmt(r["bytes_per_triangle"], ".0f"),
                     g("coherent", "mrays_per_s"), g("coherent", "ratio_vs_embree"), g("coherent", "ratio_vs_open3d"),
                     g("incoherent", "mrays_per_s"), g("incoherent", "ratio_vs_embree"),
                     g("incoherent", "ratio_vs_open3d"),
                     g("shadow", "mrays_per_s"), g("shadow", "ratio_vs_embree"), note])
    out += ["", "Throughput (public API; ratios against the peers measured in this run on the same rays)",
            _table(header, body)]
    if any("subset" in e for r in results["rows"] for e in r["rays"].values()):
        out.append("  * timed on an evenly strided subset of the rays (a full run would exceed a quarter of "
                   "--max-query-seconds)")

    header = ["scene", "structure", "rays", "kernel Mr/s", "xEmb", "nodes/ray", "tests/ray", "skips/ray",
              "meas ns/ray", "model ns/ray", "mismatch", "t rel med", "t rel max"]
    body = []
    for r in results["rows"]:
        if r["kind"] != "spacetrees" or r["status"] != "ok":
            continue
        for s, e in r["rays"].items():
            a = e.get("agreement", {})
            body.append([r["scene"], r["structure"], s + ("" if e["query"] == "closest" else " (occl)"),
                         _fmt(e.get("kernel_mrays_per_s")) + ("*" if "subset" in e else "") if "status" not in e
                         else "skip",
                         _fmt(e.get("kernel_ratio_vs_embree")), _fmt(e.get("nodes_per_ray"), ".1f"),
                         _fmt(e.get("tests_per_ray"), ".1f"), _fmt(e.get("mailbox_skips_per_ray"), ".1f"),
                         _fmt(e.get("measured_ns_per_ray"), ".0f"), _fmt(e.get("model_ns_per_ray"), ".0f"),
                         f"{a['hit_mismatches']}/{a['rays']}" if a else "-",
                         _fmt(a.get("t_rel_err_median"), ".1e"), _fmt(a.get("t_rel_err_max"), ".1e")])
    cm = results.get("cost_model")
    title = "Work per ray, cost model and agreement with Embree"
    if cm:
        title += (f" (model n*B + m*I with B = {cm['B_ns']:.2f} ns, I = {cm['I_ns']:.2f} ns fitted over "
                  f"{cm['rows']} rows; median error {100 * cm['median_rel_err']:.0f}%)")
    out += ["", title, _table(header, body)]
    peers = [r for r in results["rows"] if r["kind"] == "peer" and r["status"] == "ok" and r["structure"] == "open3d"]
    if peers:
        body = []
        for r in peers:
            for s, e in r["rays"].items():
                a = e.get("agreement", {})
                body.append([r["scene"], r["structure"], s, f"{a['hit_mismatches']}/{a['rays']}" if a else "-",
                             _fmt(a.get("t_rel_err_max"), ".1e")])
        out += ["", "Open3D against Embree", _table(["scene", "peer", "rays", "mismatch", "t rel max"], body)]
    out += ["", "Bars"]
    for b in results["bars"]:
        state = "n/a" if b["ratio"] is None else ("reported" if b["met"] is None else ("MET" if b["met"] else "NOT MET"))
        extra = f" ({b['missing']})" if b.get("missing") else ""
        if b.get("kernel_ratio") is not None:
            extra += f" (kernel alone {b['kernel_ratio']:.2f})"
        if b.get("sah_cost") is not None:
            extra += f" (SAH cost {b['sah_cost']:.1f})"
        ratio = "-" if b["ratio"] is None else f"{b['ratio']:.2f}"
        out.append(f"  [{state}] {b['text']}: {b['scene']}{' ' + b['rays'] if b['rays'] else ''}: "
                   f"ratio {ratio}{extra}")
    fc = results.get("first_call", {})
    if fc:
        out += ["", "First calls (Numba compilation or cache loading, excluded from the timings above): " + "; ".join(
            f"{k}: build {_fmt(v.get('build_seconds'))} s, intersect {_fmt(v.get('intersect_seconds'))} s, "
            f"occluded {_fmt(v.get('occluded_seconds'))} s" if "error" not in v else f"{k}: {v['error']}"
            for k, v in fc.items())]
    out += ["", "Notes"] + [f"  - {n}" for n in results["notes"]]
    return "\n".join(out)


def plot(results, path):
    """Bar chart of Mrays/s per scene and structure (peers included), one panel per ray set (Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenes = [s["scene"] for s in results["scenes"]]
    structs = []
    for r in results["rows"]:
        if r["structure"] not in structs:
            structs.append(r["structure"])
    by = {(r["scene"], r["structure"]): r for r in results["rows"]}
    sets = [s for s in RAY_SETS if any(s in r["rays"] for r in results["rows"])]
    fig, axes = plt.subplots(len(sets), 1, figsize=(max(8, 1.2 * len(scenes) * max(1, len(structs)) / 3), 3.2 * len(sets)),
                             squeeze=False)
    width = 0.8 / max(1, len(structs))
    x = np.arange(len(scenes))
    for ax, s in zip(axes[:, 0], sets):
        for k, name in enumerate(structs):
            vals = []
            for sc in scenes:
                r = by.get((sc, name))
                v = r["rays"].get(s, {}).get("mrays_per_s") if r and r["status"] == "ok" else None
                vals.append(v if v else np.nan)
            ax.bar(x + (k - (len(structs) - 1) / 2) * width, vals, width, label=name,
                   hatch="//" if name in ("embree", "open3d") else None)
        ax.set_yscale("log")
        ax.set_ylabel("Mrays/s")
        q = "any hit (shadow rays)" if s == "shadow" else "closest hit"
        ax.set_title(f"{s} rays, {q}, {results['config']['threads']} threads")
        ax.set_xticks(x)
        ax.set_xticklabels(scenes, rotation=20, fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    axes[0, 0].legend(fontsize=8, ncol=min(len(structs), 8))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(results, out_dir, with_plot=True):
    """Write ``bench.json`` (and ``bench.png``) into ``out_dir``; returns the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "bench.json"]
    with open(paths[0], "w") as fh:
        json.dump(results, fh, indent=1, default=_json_default)
    (out / "bench.partial.json").unlink(missing_ok=True)
    if with_plot:
        try:
            plot(results, out / "bench.png")
            paths.append(out / "bench.png")
        except ImportError as exc:
            results["notes"].append(f"plot skipped: {exc}")
    return paths


def _json_default(x):
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


# ---------------------------------------------------------------------------------------- command line
def _size(text):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 1024x1024, got {text!r}") from None
    if w < 1 or h < 1:
        raise argparse.ArgumentTypeError("size must be positive")
    return w, h


def _add_arguments(p):
    p.add_argument("--scenes", default=None,
                   help="comma-separated scenes: built-in names with optional :key=value parameters "
                        "(sphere:triangles=20000), 'meshes' (every mesh in --meshes), a mesh stem or file "
                        f"(default: {','.join(DEFAULT_SCENES)})")
    p.add_argument("--structures", default=None, help="comma-separated structures (default: all but brute)")
    p.add_argument("--peers", default="embree,open3d", help="comma-separated peers, or 'none' (default: embree,open3d)")
    p.add_argument("--threads", type=int, default=2, help="threads for everyone (default 2)")
    p.add_argument("--repeats", type=int, default=None, help="timed runs per measurement, median taken (default 3)")
    p.add_argument("--camera", type=_size, default=None, help="coherent rays: camera size WxH (default 1024x1024)")
    p.add_argument("--random-rays", type=int, default=None, help="incoherent rays (default 1000000)")
    p.add_argument("--stats-rays", type=int, default=None, help="rays of the counter (stats) runs (default 65536)")
    p.add_argument("--no-shadows", action="store_true", help="leave out the shadow-ray (occluded) set")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--meshes", default=None, help="folder of real meshes (default: ../shared/meshes of the project)")
    p.add_argument("--out", default="bench-results", help="output folder for bench.json and bench.png")
    p.add_argument("--max-build-seconds", type=float, default=120.0,
                   help="a structure whose build takes longer is skipped on scenes at least as large")
    p.add_argument("--max-query-seconds", type=float, default=None,
                   help="time budget per structure and ray set: when a full run (estimated from a warm-up subset) "
                        "would take over a quarter of it, time an evenly strided subset that fits (default 60, --quick 5)")
    p.add_argument("--max-triangles", default="", help="per-structure size limits, e.g. bsp=300000,octree=2000000")
    p.add_argument("--no-embree-processes", action="store_true",
                   help="measure Embree in one thread only (no multi-process figure)")
    p.add_argument("--no-plot", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--quick", action="store_true",
                   help="smoke configuration: 256x256 camera, 65536 random rays, small scenes, 1 repeat")


def config_from_args(args):
    quick = args.quick
    peers = [] if args.peers.strip().lower() in ("", "none") else [p.strip() for p in args.peers.split(",") if p.strip()]
    return make_config(
        scenes=args.scenes.split(",") if args.scenes else list(QUICK_SCENES if quick else DEFAULT_SCENES),
        structures=args.structures.split(",") if args.structures else None,
        peers=peers, threads=args.threads,
        repeats=args.repeats if args.repeats is not None else (1 if quick else 3),
        camera=args.camera or ((256, 256) if quick else (1024, 1024)),
        random_rays=args.random_rays if args.random_rays is not None else (65536 if quick else 1_000_000),
        stats_rays=args.stats_rays if args.stats_rays is not None else (16384 if quick else 65536),
        shadows=not args.no_shadows, seed=args.seed, meshes=args.meshes or default_meshes_dir(), out=args.out,
        max_build_seconds=args.max_build_seconds,
        max_query_seconds=args.max_query_seconds if args.max_query_seconds is not None else (5.0 if quick else 60.0),
        max_triangles=_parse_limits(args.max_triangles), embree_processes=not args.no_embree_processes,
        plot=not args.no_plot, progress=not args.no_progress, quick=quick,
    )


def _cmd_bench(args):
    if args.threads < 1:
        raise ValueError("--threads must be >= 1")
    for name in ("repeats", "random_rays", "stats_rays"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1")
    config = config_from_args(args)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*TBB.*")  # numba falls back to another threading layer
        results = run(config)
    paths = write(results, config["out"], config["plot"])
    print(format_report(results))
    print("\nwrote " + ", ".join(map(str, paths)))
    return 0


def add_commands(subparsers):
    """Add ``bench`` to the ``spacetrees`` command line."""
    p = subparsers.add_parser("bench", help="benchmark every structure against Embree and Open3D",
                              description=__doc__.split("\n\n")[0])
    _add_arguments(p)
    p.set_defaults(func=_cmd_bench)


def main(argv=None):
    """``spacetrees bench`` as a function: ``main(["--quick", "--out", "results"])``."""
    parser = argparse.ArgumentParser(prog="spacetrees bench")
    _add_arguments(parser)
    args = parser.parse_args(argv)
    return _cmd_bench(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
