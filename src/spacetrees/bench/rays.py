"""The bench's ray sets, rounded to float32 and given identically to every structure and peer.

* ``coherent``: the pinhole camera rays of ``Camera.default_for(scene, W, H)``;
* ``incoherent``: random rays, origins uniform in the scene bounds, directions uniform on the sphere;
* ``shadow``: from every camera hit point (offset off the surface) towards a point light above the
  scene, ``tmax = 1``: an any-hit (``occluded``) query.
"""

from __future__ import annotations

import numpy as np

RAY_SETS = ("coherent", "incoherent", "shadow")
#: The query (an :attr:`~spacetrees.Accelerator.CAPABILITIES` name) that traces each ray set.
QUERIES = {"coherent": "intersect", "incoherent": "intersect", "shadow": "occluded"}


def camera_rays(scene, width, height):
    """Float32-rounded pinhole rays of ``Camera.default_for(scene, width, height)``.

    Returns
    -------
    O, D : (width * height, 3) float32
    """
    from ..camera import Camera

    O, D = Camera.default_for(scene, width, height).rays()
    return O.astype(np.float32), D.astype(np.float32)


def random_rays(scene, n, seed):
    """``n`` float32 rays: origins uniform in the scene bounds, directions uniform on the unit sphere.

    Returns
    -------
    O, D : (n, 3) float32
    """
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

    Parameters
    ----------
    scene : Scene
    O, D : (n, 3) float32
        The rays that were traced.
    t : (n,) float64
        Their hit distances.
    prim : (n,) int64
        Their triangles, ``-1`` on a miss.

    Returns
    -------
    O, D : (h, 3) float32
        One ray per hit (``h = (prim >= 0).sum()``), the light at ``t = 1``.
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
    """Indices of an evenly strided subset of ``min(n, k)`` of ``range(n)`` (spread over the whole image).

    Returns
    -------
    (min(n, k),) int64
    """
    if n <= k:
        return np.arange(n)
    return (np.arange(k) * (n / k)).astype(np.int64)
