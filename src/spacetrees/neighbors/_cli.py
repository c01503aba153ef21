"""``spacetrees postoffice``: the post-office map, every pixel coloured by its nearest post office.

The picture is the Voronoi diagram of the offices, computed by one k-NN query (k = 1) per pixel
centre with :class:`~spacetrees.neighbors.KDTree`; the command prints the build time and the query
rate.
"""

from __future__ import annotations

import time

import numpy as np


def post_office_map(offices, size, threads=None):
    """Nearest office of every pixel centre of a ``W x H`` map of the unit square.

    Parameters
    ----------
    offices : (n, 2) float64
        Office positions in ``[0, 1)^2`` (x right, y down).
    size : (int, int)
        ``(W, H)``.
    threads : int, optional
        Query threads (default: all of Numba's).

    Returns
    -------
    nearest : (H, W) intp
        Index of the nearest office of each pixel.
    stats : dict
        ``build_s``, ``query_s`` and ``queries_per_s``.
    """
    from . import KDTree

    w, h = size
    KDTree(offices[:2]).query(offices[:2])  # load the compiled kernels outside the timings
    t0 = time.perf_counter()
    tree = KDTree(offices)
    t1 = time.perf_counter()
    ys, xs = np.mgrid[0:h, 0:w]
    pix = np.stack([(xs.ravel() + 0.5) / w, (ys.ravel() + 0.5) / h], axis=1)
    t2 = time.perf_counter()
    _, idx = tree.query(pix, workers=threads if threads else -1)
    t3 = time.perf_counter()
    return idx.reshape(h, w), {"build_s": t1 - t0, "query_s": t3 - t2, "queries_per_s": len(pix) / max(t3 - t2, 1e-12)}


def render_map(offices, nearest, seed=0):
    """RGB image ``(H, W, 3) uint8``: one random pastel colour per office, offices as dark dots."""
    h, w = nearest.shape
    rng = np.random.default_rng(seed)
    palette = (rng.uniform(0.35, 0.95, (max(1, len(offices)), 3)) * 255).astype(np.uint8)
    img = palette[nearest]
    px = np.clip((offices[:, 0] * w).astype(int), 0, w - 1)
    py = np.clip((offices[:, 1] * h).astype(int), 0, h - 1)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            img[np.clip(py + dy, 0, h - 1), np.clip(px + dx, 0, w - 1)] = (30, 30, 30)
    return img


def _cmd_postoffice(args):
    from PIL import Image

    from .._config import set_threads
    from ._samples import sample_points

    if args.points < 1:
        raise ValueError("--points must be >= 1")
    if args.threads is not None:
        set_threads(args.threads)
    offices = sample_points(args.points, 2, args.distribution, args.seed)
    nearest, stats = post_office_map(offices, args.size, args.threads)
    Image.fromarray(render_map(offices, nearest, args.seed)).save(args.output)
    w, h = args.size
    print(f"{args.points} {args.distribution} post offices, {w}x{h} map: build {stats['build_s'] * 1e3:.1f} ms, "
          f"{w * h} nearest-office queries in {stats['query_s'] * 1e3:.1f} ms "
          f"({stats['queries_per_s'] / 1e6:.2f} M queries/s); wrote {args.output}")
    return 0


def add_commands(subparsers):
    """Add ``postoffice`` to the ``spacetrees`` command line (``subparsers`` of ``argparse``)."""
    from .._cliargs import size_arg
    from ._samples import DISTRIBUTIONS

    p = subparsers.add_parser("postoffice", help="colour a map by the nearest of N post offices (Voronoi, k-NN)")
    p.add_argument("--points", type=int, default=1000, help="number of post offices (default 1000)")
    p.add_argument("--distribution", choices=DISTRIBUTIONS, default="uniform")
    p.add_argument("--size", type=size_arg, default=(1024, 768), help="map size WxH (default 1024x768)")
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-o", "--output", default="postoffice.png")
    p.set_defaults(func=_cmd_postoffice)
