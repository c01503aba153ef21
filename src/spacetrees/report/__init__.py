"""``spacetrees report``: one self-contained HTML page (images inlined as ``data:`` URIs, no network)
with the bench table, plots, structure pictures and heat maps for a scene or mesh, and the 2-D
teaching pictures.

The table is measured here (build seconds, bytes, closest-hit Mrays/s on the page's camera rays,
nodes and triangle tests per ray, one warm-up then the median of ``repeats``), or read from a
``spacetrees bench`` results file (``bench.json``: its plain-text tables and its plot are included).

The page carries a short inline script that counts the images that decoded and are not blank, and
records the counts and any script error on ``<body>`` (``data-images``, ``data-loaded``,
``data-nonblank``, ``data-errors``), for checks in a headless browser.
"""

from __future__ import annotations

import base64
import datetime
import html
import io
import json
import os
import time
from pathlib import Path

import numpy as np

#: Structures whose build is too slow for large scenes on a default page (listed explicitly, they run).
SLOW_ON_LARGE = {"bsp": 50_000}

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em; max-width: 1200px; color: #222; }
table { border-collapse: collapse; margin: 1em 0; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: right; }
th:first-child, td:first-child { text-align: left; }
figure { display: inline-block; margin: 0.4em; vertical-align: top; }
figcaption { font-size: 0.85em; color: #555; max-width: 100%; }
pre { background: #f4f4f4; padding: 0.6em; overflow-x: auto; font-size: 0.8em; }
.note { color: #666; font-size: 0.9em; }
"""

_CHECK = """
window.__errors = [];
window.addEventListener('error', function (e) { window.__errors.push(String(e.message)); });
window.addEventListener('load', function () {
  var imgs = document.images, loaded = 0, nonblank = 0;
  for (var i = 0; i < imgs.length; i++) {
    var im = imgs[i];
    if (!(im.complete && im.naturalWidth > 0)) continue;
    loaded++;
    var c = document.createElement('canvas');
    c.width = im.naturalWidth; c.height = im.naturalHeight;
    var g = c.getContext('2d'); g.drawImage(im, 0, 0);
    var d = g.getImageData(0, 0, c.width, c.height).data, lo = 255, hi = 0;
    for (var k = 0; k < d.length; k += 4) { var v = d[k] + d[k + 1] + d[k + 2]; if (v < lo) lo = v; if (v > hi) hi = v; }
    if (hi - lo > 30) nonblank++;
  }
  var b = document.body;
  b.setAttribute('data-images', imgs.length); b.setAttribute('data-loaded', loaded);
  b.setAttribute('data-nonblank', nonblank); b.setAttribute('data-errors', window.__errors.length);
});
"""


def png_data_uri(image):
    """A ``data:image/png;base64,...`` URI of an (H, W, 3) uint8 image."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image, np.uint8)).save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _figure_uri(fig):
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def measure_table(scene, structures, camera, repeats=3, threads=None):
    """Per structure: build seconds, MB, closest-hit Mrays/s on ``camera``'s rays, mean nodes and tests
    per ray (one warm-up, then the median of ``repeats``). Returns the rows and the built structures."""
    from ..accel import build

    o, d = camera.rays()
    rows, built = [], {}
    for name in structures:
        accel = build(scene, name)
        accel.intersect(o[:64], d[:64], threads=threads)  # load the compiled kernels outside the timing
        _, stats = accel.intersect(o, d, stats=True, threads=threads)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            accel.intersect(o, d, threads=threads)
            times.append(time.perf_counter() - t0)
        sec = float(np.median(times))
        rows.append({"structure": name, "build_s": accel.build_seconds, "mbytes": accel.nbytes / 1e6,
                     "mrays_s": len(o) / sec / 1e6, "nodes": float(stats.nodes.mean()),
                     "tests": float(stats.tests.mean())})
        built[name] = accel
    return rows, built


def _plots(rows):
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    names = [r["structure"] for r in rows]
    fig = Figure(figsize=(9, 3))
    axes = fig.subplots(1, 3)
    for ax, key, title, log in ((axes[0], "mrays_s", "closest hit, Mrays/s", False),
                                (axes[1], "nodes", "nodes visited per ray", True),
                                (axes[2], "tests", "triangle tests per ray", True)):
        vals = [max(r[key], 1e-3) for r in rows]
        ax.bar(names, vals, color="#3b7dd8")
        ax.set_title(title, fontsize=9)
        if log:
            ax.set_yscale("log")
        ax.tick_params(axis="x", labelrotation=40, labelsize=8)
        ax.tick_params(axis="y", labelsize=8)
    fig.tight_layout()
    return _figure_uri(fig)


def _table_html(rows, threads):
    head = ("structure", "build s", "MB", "Mrays/s", "nodes/ray", "tests/ray")
    out = ["<table><tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>"]
    for r in rows:
        out.append(f"<tr><td>{html.escape(r['structure'])}</td><td>{r['build_s']:.3f}</td><td>{r['mbytes']:.1f}</td>"
                   f"<td>{r['mrays_s']:.2f}</td><td>{r['nodes']:.1f}</td><td>{r['tests']:.1f}</td></tr>")
    out.append("</table>")
    return "\n".join(out)


def _img(uri, caption, width=None):
    w = f' width="{width}"' if width else ""
    return (f'<figure><img src="{uri}" alt="{html.escape(caption)}"{w}>'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


def _bench_section(bench):
    from ..bench.plotting import plot
    from ..bench.report import format_report

    path = Path(bench)
    if path.is_dir():
        path = path / "bench.json"
    results = json.loads(path.read_text())
    parts = [f"<h2>Bench results ({html.escape(str(path))})</h2>", f"<pre>{html.escape(format_report(results))}</pre>"]
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        png = Path(tmp) / "bench.png"
        try:
            plot(results, png)
        except Exception as exc:  # a results file without the plotted fields: say so, keep the page
            parts.append(f'<p class="note">no bench plot: {html.escape(str(exc))}</p>')
        else:
            if png.exists():
                uri = "data:image/png;base64," + base64.b64encode(png.read_bytes()).decode("ascii")
                parts.append(_img(uri, "bench plot (spacetrees bench)"))
    return "\n".join(parts)


def write_report(scene, path, structures=None, size=(320, 240), title=None, bench=None, repeats=3, threads=None,
                 planar=True, heatmaps=("nodes", "tests")):
    """Write the report page for ``scene`` to ``path``.

    Parameters
    ----------
    scene : Scene
    path : str or Path
        The HTML file written.
    structures : sequence of str, optional
        Default: every ray structure but ``brute`` (``bsp`` only below 50,000 triangles).
    size : (int, int)
        Size of the pictures and of the camera ray set timed.
    title : str, optional
    bench : str or Path, optional
        A ``spacetrees bench`` results folder or ``bench.json`` to include.
    repeats : int
        Timed repetitions per structure (median).
    threads : int, optional
    planar : bool
        Include the 2-D teaching pictures.
    heatmaps : tuple of str
        Counters drawn per structure (``"nodes"``, ``"tests"``).

    Returns
    -------
    dict
        ``rows`` (the table), ``images`` (count) and ``skipped`` structures.
    """
    from ..accel import structures as all_structures
    from ..bench.machine import machine_info
    from ..camera import Camera
    from ..show import heatmap_picture, structure_picture

    skipped = []
    if structures is None:
        structures = [s for s in all_structures() if s != "brute"]
        for s, limit in SLOW_ON_LARGE.items():
            if s in structures and scene.n_triangles > limit:
                structures.remove(s)
                skipped.append(s)
    cam = Camera.default_for(scene, *size)
    rows, built = measure_table(scene, structures, cam, repeats, threads)
    import numba

    info = machine_info(threads or numba.get_num_threads())
    title = title or f"spacetrees report: {scene.n_triangles:,} triangles"
    images = 0
    body = [f"<h1>{html.escape(title)}</h1>",
            f'<p class="note">{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC; '
            f"{html.escape(str(info.get('cpu_model', info.get('cpu'))))}, {info.get('cores')} cores, "
            f"{info.get('threads')} Numba threads; load {', '.join(f'{x:.2f}' for x in os.getloadavg())}; "
            f"{scene.n_triangles:,} triangles, {len(scene.names)} geometr{'y' if len(scene.names) == 1 else 'ies'}; "
            f"camera rays {size[0]}x{size[1]}</p>",
            "<h2>Structures on this scene</h2>", _table_html(rows, threads)]
    if skipped:
        body.append(f'<p class="note">not built here (slow on {scene.n_triangles:,} triangles; name them to include them): '
                    f"{', '.join(skipped)}</p>")
    body.append(_img(_plots(rows), "throughput and work per ray"))
    images += 1
    if bench:
        body.append(_bench_section(bench))
        images += body[-1].count("<img")
    body.append("<h2>How each structure divides space</h2>")
    for name, accel in built.items():
        info = accel.info()
        size_note = ", ".join(f"{info[k]:,} {k}" for k in ("nodes", "cells", "leaves", "depth") if isinstance(info.get(k), int))
        body.append(_img(png_data_uri(structure_picture(accel, cam)), f"{name}: {size_note}" if size_note else name))
        images += 1
    for counter in heatmaps:
        body.append(f"<h2>Heat map: {'nodes visited' if counter == 'nodes' else 'triangle tests'} per pixel</h2>")
        for name, accel in built.items():
            image, values = heatmap_picture(accel, cam, counter)
            body.append(_img(png_data_uri(image), f"{name}: mean {values.mean():.1f}, max {values.max()}"))
            images += 1
    if planar:
        from ..planar import STRUCTURES, heatmap, picture, teaching_scene

        pts, segs = teaching_scene()
        body.append("<h2>The 2-D teaching scene</h2>")
        for s in STRUCTURES:
            body.append(_img(png_data_uri(picture(pts, segs, s, (size[1], size[1]))), s))
            images += 1
        image, _ = heatmap(pts, (size[1], size[1]))
        body.append(_img(png_data_uri(image), "quadtree: cells per nearest-point query"))
        images += 1
    page = ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{_STYLE}</style><script>{_CHECK}</script></head>\n"
            "<body>\n" + "\n".join(body) + "\n</body></html>\n")
    Path(path).write_text(page, encoding="utf-8")
    return {"rows": rows, "images": images, "skipped": skipped}
