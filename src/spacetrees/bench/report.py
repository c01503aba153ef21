"""The bench's results as text and files: the plain-text tables of the terminal and ``bench.json``.

The report states measured facts only (throughput, ratios against the peers measured in the same run,
work per ray, the cost model, agreement); a project's own targets are evaluated elsewhere, from
``bench.json`` (``benchmarks/targets.py`` in the spacetrees repository).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .plotting import plot
from .rays import RAY_SETS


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
    """The plain-text tables of a results dict (of :func:`~spacetrees.bench.run`).

    Returns
    -------
    str
    """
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
            if r.get("processes_error"):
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
    fc = results.get("first_call", {})
    if fc:
        out += ["", "First calls (Numba compilation or cache loading, excluded from the timings above): " + "; ".join(
            f"{k}: build {_fmt(v.get('build_seconds'))} s, intersect {_fmt(v.get('intersect_seconds'))} s, "
            f"occluded {_fmt(v.get('occluded_seconds'))} s" if "error" not in v else f"{k}: {v['error']}"
            for k, v in fc.items())]
    out += ["", "Notes"] + [f"  - {n}" for n in results["notes"]]
    return "\n".join(out)


def write(results, out_dir, with_plot=True):
    """Write ``bench.json`` (and ``bench.png``) into ``out_dir``, removing the partial results of the run.

    Returns
    -------
    list of Path
        The files written (a plot that cannot be made is a note in ``results``).
    """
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


def write_partial(out_dir, partial):
    """Write ``partial`` (the scenes and rows so far) to ``out_dir/bench.partial.json``, in case a long
    run is interrupted; a folder that cannot be written is passed over."""
    try:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        with open(Path(out_dir) / "bench.partial.json", "w") as fh:
            json.dump(partial, fh, indent=1, default=_json_default)
    except OSError:
        pass
