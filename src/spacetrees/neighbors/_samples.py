"""Point sets of the post-office problem: uniform, or clustered like towns on a map."""

from __future__ import annotations

import numpy as np

DISTRIBUTIONS = ("uniform", "clustered")


def sample_points(n, m=2, distribution="uniform", seed=0):
    """``n`` points in the unit cube ``[0, 1)^m``.

    Parameters
    ----------
    n, m : int
        Number and dimension of the points.
    distribution : {"uniform", "clustered"}
        Uniform points, or Gaussian clusters (``max(2, sqrt(n) / 2)`` clusters at uniform centres, each
        with its own spread between 0.002 and 0.03, wrapped into the cube): most of space is empty and
        a few places are crowded.
    seed : int

    Returns
    -------
    (n, m) float64
    """
    if distribution not in DISTRIBUTIONS:
        raise ValueError(f"distribution must be one of {DISTRIBUTIONS}, got {distribution!r}")
    rng = np.random.default_rng(seed)
    if distribution == "uniform":
        return rng.random((n, m))
    clusters = max(2, int(np.sqrt(n) / 2))
    centre = rng.random((clusters, m))
    spread = rng.uniform(0.002, 0.03, clusters)
    which = rng.integers(0, clusters, n)
    pts = centre[which] + rng.normal(size=(n, m)) * spread[which, None]
    return np.mod(pts, 1.0)
