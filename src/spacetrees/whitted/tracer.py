"""The Whitted ray tracer, written wavefront style over any :class:`~spacetrees.Accelerator`.

Every generation of rays (camera rays, then the reflected and refracted rays they spawn, and the shadow
rays of each generation toward each light) goes through one batched query of the structure
(``accel.intersect`` / ``accel.occluded``), never one Python call per ray. Shading follows Whitted
(1980): ambient + Lambert + Blinn-Phong highlight per light (hard shadows from shadow rays), plus a
mirror ray and a refracted ray weighted by the material and Schlick's Fresnel term, with total internal
reflection past the critical angle. Recursion stops at ``depth`` or when a ray's weight (its
contribution to the pixel) falls below ``min_weight``: the lecture's "trace fewer rays" (adaptive
depth control, Hall and Greenberg 1983).

Caches (the lecture's "do fewer ray-surface intersection tests"; Arvo and Kirk, "A survey of ray
tracing acceleration techniques", in Glassner (ed.), *An Introduction to Ray Tracing*, 1989):

* **Shadow object caching** (``shadow_cache="object"``): per light, the geometry (object) that blocked
  a shadow ray is remembered, and the next shadow ray toward that light is tested first against that
  object's own hierarchy (a sub-accelerator of the same structure and precision over the object's
  triangles alone). If it blocks, the shadow is known; otherwise the whole structure answers.
  ``"triangle"`` remembers the one blocking triangle instead (:meth:`Accelerator.blocks`).
* **Last-hit cache for camera rays** (``primary_cache=True``): the triangle hit by the neighbouring
  camera ray is tested first; when the ray meets it at distance ``t``, the closest-hit query runs on
  ``[0, t]`` only (a shorter ray prunes more of the structure) and finds the same hit.

To stay batched, "the previous ray" is the ray of the same pixel column in the first row of the ray's
band of ``cache_band`` rows: the first rows of the bands are traced in one batch and fill the cache,
the other rows are then answered from it in one batch per cached object. Neither cache changes the
image (the tests compare images with the caches on and off pixel for pixel).
"""

from __future__ import annotations

import time
import weakref

import numpy as np

from .._validate import check_choice, check_float, check_int
from .materials import Materials, check_lights

#: Per-geometry sub-accelerators of each structure (for shadow object caching), built on first use and
#: kept as long as the structure lives.
_SUBS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()

#: Batches of fewer rays than this are queried on one thread: a parallel query's start-up (waking the
#: other threads, then waiting at the barrier) costs more than such a batch's work, by far so on a
#: loaded machine (1-8 ms serial against 8-48 ms on 2 threads for 100 rays at a load of 20 on 2 cores).
SERIAL_BELOW = 16384

#: Sky colours of rays that leave the scene (horizon, zenith).
SKY = (np.array([0.78, 0.84, 0.95]), np.array([0.22, 0.38, 0.78]))


def jittered_rays(camera, rows, spp, rng):
    """Camera rays for ``spp`` samples per pixel of image rows ``rows[0]..rows[1]-1``.

    With ``spp = 1`` the ray goes through the pixel centre (as :meth:`Camera.rays`); otherwise the
    samples are jittered: stratified on a ``k x k`` grid of the pixel when ``spp = k*k``, uniform
    in the pixel otherwise.

    Returns
    -------
    origins, directions : (n, 3) float64
        ``n = (rows[1]-rows[0]) * width * spp``, pixel-major (the ``spp`` samples of a pixel together).
    pixel : (n,) int64
        Flat pixel index (``row * width + column``) of each sample.
    """
    w, h = camera.width, camera.height
    r0, r1 = rows
    pix = np.repeat(np.arange(r0 * w, r1 * w, dtype=np.int64), spp)
    n = len(pix)
    if spp == 1:
        jx = jy = np.full(n, 0.5)
    else:
        k = int(round(np.sqrt(spp)))
        if k * k == spp:
            cell = np.tile(np.arange(spp), n // spp)
            jx = (cell % k + rng.random(n)) / k
            jy = (cell // k + rng.random(n)) / k
        else:
            jx, jy = rng.random(n), rng.random(n)
    half = np.tan(np.radians(camera.fov) / 2)
    xs = (2 * ((pix % w) + jx) / w - 1) * half * (w / h)
    ys = (1 - 2 * ((pix // w) + jy) / h) * half
    d = camera.forward + xs[:, None] * camera.right + ys[:, None] * camera.true_up
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.ascontiguousarray(np.broadcast_to(camera.eye, d.shape), np.float64), d, pix


def refraction_cosine(cos_i, eta):
    """Snell's law for unit vectors: the cosine of the refracted ray's angle to the normal.

    Parameters
    ----------
    cos_i : (n,) float
        Cosine of the angle of incidence (between the reversed ray and the normal on its side), >= 0.
    eta : (n,) float
        Ratio of the indices of refraction, ``n_from / n_to``.

    Returns
    -------
    cos_t : (n,) float64
        ``sqrt(1 - eta**2 (1 - cos_i**2))`` (0 under total internal reflection).
    tir : (n,) bool
        Total internal reflection: ``eta * sin_i > 1`` (beyond the critical angle).
    """
    sin2_t = eta * eta * np.clip(1 - cos_i * cos_i, 0, None)
    tir = sin2_t > 1
    return np.sqrt(np.clip(1 - sin2_t, 0, None)), tir


def refract(D, N, cos_i, eta, cos_t):
    """Refracted unit directions ``eta*D + (eta*cos_i - cos_t)*N`` (``N`` facing the incoming ray ``D``)."""
    return eta[:, None] * D + (eta * cos_i - cos_t)[:, None] * N


def schlick(cos_i, cos_t, ior, entering, tir):
    """Schlick's approximation of the Fresnel reflectance at an air/``ior`` interface.

    ``R = R0 + (1 - R0)(1 - cos)^5`` with ``R0 = ((ior - 1)/(ior + 1))^2`` and ``cos`` the cosine on the
    side of the lower index (the incident one when entering, the refracted one when leaving); 1 under
    total internal reflection.
    """
    r0 = ((ior - 1) / (ior + 1)) ** 2
    c = np.where(entering, cos_i, cos_t)
    return np.where(tir, 1.0, r0 + (1 - r0) * (1 - c) ** 5)


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def _unit(v):
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


class _Tracer:
    """State of one :func:`render` call: the structure, the material table, the caches, the counters."""

    def __init__(self, accel, camera, materials, lights, depth, min_weight, shadow_cache, primary_cache, band,
                 threads, background, work=False):
        self.accel = accel
        self.work = {"primary": [0, 0], "secondary": [0, 0], "shadow": [0, 0]} if work else None
        self.scene = scene = accel.scene
        self.cam = camera
        self.M = materials.arrays()
        self.lights = lights
        self.depth = depth
        self.min_weight = min_weight
        self.shadow_cache = shadow_cache
        self.primary_cache = primary_cache
        self.band = band
        self.threads = threads
        self.background = background
        lo, hi = scene.bounds
        self.eps = 1e-5 * max(float(np.linalg.norm(hi - lo)), 1e-9)
        self.geom = scene.prim_geom  # triangles, then spheres
        # the triangles as the structure stores them (its dtype), for the last-hit cache's distance
        self.V = scene.vertices.astype(accel.dtype).astype(np.float64)
        self.vn = None
        if self.M.smooth.any():
            tri = scene.triangles
            fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # area-weighted
            vn = np.zeros_like(scene.vertices)
            for k in range(3):
                np.add.at(vn, scene.faces[:, k], fn)
            self.vn = _unit(vn)
        self.sub = _SUBS.setdefault(accel, {})  # geometry id -> sub-accelerator over its triangles
        self.stats = {
            "primary_rays": 0, "reflected_rays": 0, "refracted_rays": 0, "shadow_rays": 0,
            "total_internal_reflections": 0, "cut_by_weight": 0, "cut_by_depth": 0,
            "shadow_cache": shadow_cache, "shadow_cache_tested": 0, "shadow_cache_hits": 0, "shadow_traversals": 0,
            "shadow_blocked": 0, "sub_accelerators": 0, "primary_cache_tested": 0, "primary_cache_hits": 0,
            "primary_cache_same": 0, "primary_hits": 0,
            "generations": 0, "seconds": {"primary": 0.0, "secondary": 0.0, "shadow": 0.0, "sub_build": 0.0,
                                          "shade": 0.0, "total": 0.0},
        }

    # ---------------------------------------------------------------- queries (and their work)
    def _count(self, phase, nodes, tests):
        if self.work is not None:
            self.work[phase][0] += nodes
            self.work[phase][1] += tests

    def _threads(self, n):
        return 1 if n < SERIAL_BELOW else self.threads

    def _closest(self, acc, O, D, tmax, phase):
        if self.work is None:
            return acc.intersect(O, D, 0.0, tmax, threads=self._threads(len(O)))
        h, s = acc.intersect(O, D, 0.0, tmax, stats=True, threads=self._threads(len(O)))
        self._count(phase, int(s.nodes.sum()), int(s.tests.sum()))
        return h

    def _any(self, acc, O, D, tmax, prim=False):
        """Any-hit shadow query: blocked (bool) or, with ``prim``, a blocking triangle id (-1: none)."""
        out = (acc.occluder if prim else acc.occluded)(O, D, 0.0, tmax, threads=self._threads(len(O)))
        if self.work is not None:
            _, s = acc.occluded(O, D, 0.0, tmax, stats=True, threads=self._threads(len(O)))
            self._count("shadow", int(s.nodes.sum()), int(s.tests.sum()))
        return out

    def intersect(self, O, D, pix, primary):
        t0 = time.perf_counter()
        a = self.accel
        if not (primary and self.primary_cache):
            h = self._closest(a, O, D, np.inf, "secondary" if not primary else "primary")
            out = (h.t, h.prim, h.u, h.v, h.geom, h.normal)
        else:
            out = self._cached_primary(O, D, pix)
        self.stats["seconds"]["primary" if primary else "secondary"] += time.perf_counter() - t0
        return out

    def _bands(self, pix):
        w = self.cam.width
        row = pix // w
        band = row // self.band
        key = (band - band.min()) * w + pix % w if len(pix) else band
        return row % self.band == 0, key, (int(band.max() - band.min()) + 1) * w if len(pix) else 0

    def _cached_primary(self, O, D, pix):
        a, st = self.accel, self.stats
        n = len(O)
        t = np.empty(n)
        prim = np.empty(n, np.int64)
        u = np.empty(n)
        v = np.empty(n)
        geom = np.empty(n, np.int32)
        normal = np.empty((n, 3))

        def put(idx, h):
            t[idx], prim[idx], u[idx], v[idx], geom[idx], normal[idx] = h.t, h.prim, h.u, h.v, h.geom, h.normal

        anchor, key, size = self._bands(pix)
        ai = np.flatnonzero(anchor)
        ri = np.flatnonzero(~anchor)
        ha = self._closest(a, O[ai], D[ai], np.inf, "primary")
        put(ai, ha)
        table = np.full(size, -1, np.int64)
        table[key[ai]] = ha.prim
        cand = table[key[ri]]
        st["primary_cache_tested"] += len(ri)
        met = a.blocks(O[ri], D[ri], cand, threads=self._threads(len(ri)))
        self._count("primary", 0, int((cand >= 0).sum()))
        qi, qc = ri[met], cand[met]
        # distance to the cached triangle's plane (in the structure's precision), widened a little:
        # any bound >= the true closest distance gives the same closest hit
        on_tri = qc < self.scene.n_triangles  # a cached sphere does not shorten the ray
        tri = self.V[self.scene.faces[np.where(on_tri, qc, 0)]] if self.scene.n_triangles else np.zeros((len(qc), 3, 3))
        nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        with np.errstate(divide="ignore", invalid="ignore"):
            tc = _dot(tri[:, 0] - O[qi], nrm) / _dot(D[qi], nrm)
        tc = np.where(np.isfinite(tc) & on_tri, tc * (1 + 1e-6) + 1e-12, np.inf)
        hq = self._closest(a, O[qi], D[qi], tc, "primary")
        ok = hq.prim >= 0
        put(qi[ok], type(hq)(*(f[ok] for f in hq)))
        st["primary_cache_hits"] += int(ok.sum())
        st["primary_cache_same"] += int((hq.prim[ok] == qc[ok]).sum())
        rest = np.concatenate([ri[~met], qi[~ok]])
        if len(rest):
            put(rest, self._closest(a, O[rest], D[rest], np.inf, "primary"))
        return t, prim, u, v, geom, normal

    # ---------------------------------------------------------------- shadow rays
    def occluded(self, O, D, tmax, pix, light):
        """Shadow rays ``O + s*D``, ``s in [0, tmax]``, toward light ``light`` (per ray): (n,) bool."""
        t0 = time.perf_counter()
        a, st = self.accel, self.stats
        n = len(O)
        st["shadow_rays"] += n
        if self.shadow_cache == "off" or n == 0:
            st["shadow_traversals"] += n
            out = self._any(a, O, D, tmax)
            st["shadow_blocked"] += int(out.sum())
            st["seconds"]["shadow"] += time.perf_counter() - t0
            return out
        blocked = np.zeros(n, bool)
        anchor, key, size = self._bands(pix)
        key = key + light * size  # one cache per light
        size *= len(self.lights)
        ai = np.flatnonzero(anchor)
        ri = np.flatnonzero(~anchor)
        occ = self._any(a, O[ai], D[ai], tmax[ai], prim=True)
        st["shadow_traversals"] += len(ai)
        blocked[ai] = occ >= 0
        if self.shadow_cache == "object":
            occ = np.where(occ >= 0, self.geom[np.maximum(occ, 0)], -1)
        table = np.full(size, -1, np.int64)
        table[key[ai]] = occ
        cand = table[key[ri]]
        tested = cand >= 0
        st["shadow_cache_tested"] += int(tested.sum())
        answered = np.zeros(len(ri), bool)
        if self.shadow_cache == "triangle":
            answered = a.blocks(O[ri], D[ri], cand, 0.0, tmax[ri], threads=self._threads(len(ri)))
            self._count("shadow", 0, int(tested.sum()))
        else:
            for g in np.unique(cand[tested]):
                sel = np.flatnonzero(cand == g)
                sub = self._sub(int(g))
                idx = ri[sel]
                answered[sel] = self._any(sub, O[idx], D[idx], tmax[idx])
        st["shadow_cache_hits"] += int(answered.sum())
        blocked[ri[answered]] = True
        rest = ri[~answered]
        if len(rest):
            st["shadow_traversals"] += len(rest)
            blocked[rest] = self._any(a, O[rest], D[rest], tmax[rest])
        st["shadow_blocked"] += int(blocked.sum())
        st["seconds"]["shadow"] += time.perf_counter() - t0
        return blocked

    def _sub(self, g):
        """The sub-accelerator over geometry ``g``'s triangles (same structure and precision), built once
        per structure (``stats["sub_accelerators"]`` and ``seconds["sub_build"]`` count the builds of
        this call)."""
        sub = self.sub.get(g)
        if sub is None:
            from ..accel import build
            from ..scene import Scene

            t0 = time.perf_counter()
            m = self.scene.n_triangles
            faces = self.scene.faces[self.geom[:m] == g]
            sph = self.scene.spheres[self.geom[m:] == g]
            sub = build(Scene(self.scene.vertices, faces, spheres=(sph[:, :3], sph[:, 3]) if len(sph) else None),
                        self.accel.NAME, dtype=self.accel.options["dtype"])
            self.sub[g] = sub
            self.stats["sub_accelerators"] += 1
            self.stats["seconds"]["sub_build"] += time.perf_counter() - t0
        return sub

    # ---------------------------------------------------------------- one chunk of the image
    def trace(self, O, D, pix, nsamples, image, sample):
        """Trace camera rays ``O, D`` (sample ids ``sample``) and all their descendants into ``image``."""
        st, M = self.stats, self.M
        W = np.ones((len(O), 3))
        st["primary_rays"] += len(O)
        for gen in range(self.depth + 1):
            if len(O) == 0:
                break
            st["generations"] = max(st["generations"], gen + 1)
            t, prim, u, v, geom, ng = self.intersect(O, D, pix, gen == 0)
            t0 = time.perf_counter()
            hit = prim >= 0
            if gen == 0:
                st["primary_hits"] += int(hit.sum())
            miss = ~hit
            if miss.any():
                s = np.clip(D[miss, 2], 0, 1) ** 0.5
                sky = (1 - s)[:, None] * SKY[0] + s[:, None] * SKY[1] if self.background is None else self.background
                np.add.at(image, sample[miss], W[miss] * sky)
            if not hit.any():
                st["seconds"]["shade"] += time.perf_counter() - t0
                break
            O, D, W, pix, sample = O[hit], D[hit], W[hit], pix[hit], sample[hit]
            t, prim, u, v, g, ng = t[hit], prim[hit], u[hit], v[hit], geom[hit], ng[hit]
            p = O + D * t[:, None]
            cos_g = _dot(D, ng)
            entering = cos_g < 0
            side = np.where(entering, 1.0, -1.0)
            ng = ng * side[:, None]  # faces the incoming ray
            ns = ng
            smooth = M.smooth[g] & (prim < self.scene.n_triangles)  # a sphere's normal is already smooth
            if smooth.any() and self.vn is not None:
                f = self.scene.faces[prim[smooth]]
                w0 = (1 - u[smooth] - v[smooth])[:, None]
                vn = self.vn
                n_i = _unit(w0 * vn[f[:, 0]] + u[smooth, None] * vn[f[:, 1]] + v[smooth, None] * vn[f[:, 2]])
                n_i *= side[smooth, None]
                ok = (_dot(n_i, D[smooth]) < 0) & (np.linalg.norm(n_i, axis=1) > 0)
                ns = ng.copy()
                ns[np.flatnonzero(smooth)[ok]] = n_i[ok]
            kd, amb, ks, shin = M.diffuse[g], M.ambient[g], M.specular[g], M.shininess[g]
            kr, kt, ior = M.reflectivity[g], M.transparency[g], M.ior[g]
            local_w = np.clip(1 - kr - kt, 0, 1)
            colour = (amb * local_w)[:, None] * kd
            p_out = p + ng * self.eps
            # lights: points seen from inside a transparent object are lit only through it (not shaded)
            shade = entering | (kt == 0)
            st["seconds"]["shade"] += time.perf_counter() - t0
            # shadow rays toward every light in one batch (per-ray intervals; the caches key on the light)
            t1 = time.perf_counter()
            per_light = []
            for k, (kind, vec, lcol) in enumerate(self.lights):
                if kind == "point":
                    Ls = vec - p_out
                    L = _unit(Ls)
                    tmax = 1.0 - 1e-6
                else:
                    L = np.broadcast_to(-vec, p.shape)
                    Ls = L
                    tmax = np.inf
                ndl = _dot(ns, L)
                idx = np.flatnonzero(shade & (_dot(ng, L) > 0) & (ndl > 0))
                per_light.append((k, L, ndl, idx, Ls[idx], np.full(len(idx), tmax)))
            st["seconds"]["shade"] += time.perf_counter() - t1
            counts = [len(x[3]) for x in per_light]
            if sum(counts):
                allidx = np.concatenate([x[3] for x in per_light])
                light = np.repeat(np.arange(len(per_light)), counts)
                vis = ~self.occluded(p_out[allidx], np.concatenate([x[4] for x in per_light]),
                                     np.concatenate([x[5] for x in per_light]), pix[allidx], light)
                t1 = time.perf_counter()
                start = 0
                for (k, L, ndl, idx, _, _), cnt in zip(per_light, counts):
                    idx = idx[vis[start:start + cnt]]
                    start += cnt
                    H = _unit(L[idx] - D[idx])
                    spec = ks[idx] * np.clip(_dot(ns[idx], H), 0, None) ** shin[idx]
                    colour[idx] += self.lights[k][2] * ((local_w[idx] * ndl[idx])[:, None] * kd[idx] + spec[:, None])
                st["seconds"]["shade"] += time.perf_counter() - t1
            t1 = time.perf_counter()
            np.add.at(image, sample, W * colour)
            # ------------------------------------------------ spawn the next generation
            cos_i = -_dot(D, ns)
            eta = np.where(entering, 1.0 / ior, ior)
            glass = kt > 0
            cos_t, tir = refraction_cosine(cos_i, eta)
            tir &= glass
            fres = schlick(cos_i, cos_t, ior, entering, tir)
            wr = kr + kt * fres
            wt = kt * (1 - fres)
            st["total_internal_reflections"] += int(tir.sum())
            new = []
            for kind, w_k in (("reflected", wr), ("refracted", wt)):
                want = w_k > 0
                if not want.any():
                    continue
                Wn = W * w_k[:, None]
                heavy = want & (Wn.max(axis=1) >= self.min_weight)
                st["cut_by_weight"] += int((want & ~heavy).sum())
                if gen == self.depth:
                    st["cut_by_depth"] += int(heavy.sum())
                    continue
                i = np.flatnonzero(heavy)
                if len(i) == 0:
                    continue
                Di, ni, gi = D[i], ns[i], ng[i]
                if kind == "reflected":
                    Dn = Di + 2 * cos_i[i, None] * ni
                    bad = _dot(Dn, gi) <= 0  # a smooth normal bent it below the surface: use the flat one
                    Dn[bad] = Di[bad] - 2 * _dot(Di[bad], gi[bad])[:, None] * gi[bad]
                    On = p_out[i]
                else:
                    Dn = refract(Di, ni, cos_i[i], eta[i], cos_t[i])
                    bad = _dot(Dn, gi) >= 0  # bent back by a smooth normal: refract about the flat one
                    if bad.any():
                        ci = -_dot(Di[bad], gi[bad])
                        ct, _ = refraction_cosine(ci, eta[i][bad])
                        Dn[bad] = refract(Di[bad], gi[bad], ci, eta[i][bad], ct)
                    On = p[i] - gi * self.eps
                st[f"{kind}_rays"] += len(i)
                new.append((On, _unit(Dn), Wn[i], pix[i], sample[i]))
            st["seconds"]["shade"] += time.perf_counter() - t1
            if not new:
                break
            O, D, W, pix, sample = (np.concatenate(x) for x in zip(*new))
            order = np.argsort(pix, kind="stable")  # keep the rays in image order (coherent batches)
            O, D, W, pix, sample = O[order], D[order], W[order], pix[order], sample[order]
            O, D = np.ascontiguousarray(O), np.ascontiguousarray(D)


def render(accel, camera, materials=None, lights=None, *, depth=5, spp=1, min_weight=0.01, shadow_cache="object",
           primary_cache=True, cache_band=4, seed=0, background=None, threads=None, progress=False,
           chunk_rays=1 << 17, work=False):
    """Whitted-style ray tracing of ``accel.scene`` through ``camera``.

    Parameters
    ----------
    accel : Accelerator
        Any structure over the scene (all give the same image).
    camera : Camera
    materials : Materials, optional
        One material per geometry (default: diffuse palette colours).
    lights : sequence of PointLight / DirectionalLight, optional
        Default: a point light above and in front of the camera.
    depth : int
        Maximum recursion depth (0: camera rays and shadow rays only).
    spp : int
        Samples per pixel (jittered supersampling; stratified when a square number).
    min_weight : float
        Adaptive cut-off: a reflected or refracted ray whose weight (its largest colour channel's
        contribution to the pixel) is below this is not traced.
    shadow_cache : {"object", "triangle", "off"}
        Shadow caching granularity (see the module docstring).
    primary_cache : bool
        Last-hit cache for camera rays.
    cache_band : int
        Rows per cache band (the first row of a band fills the caches of the rows below it).
    seed : int
        Seed of the jitter.
    background : (3,) float, optional
        Colour of rays that leave the scene (default: a sky gradient, z up).
    threads : int, optional
        Numba threads of the queries (default: all); batches of fewer than :data:`SERIAL_BELOW`
        rays run on one.
    progress : bool
        Show a tqdm progress bar (rows).
    chunk_rays : int
        Camera samples traced together (rows are grouped into chunks of about this many).
    work : bool
        Also count the structure's work per phase (node visits and triangle tests of camera,
        secondary and shadow rays, cache tests included) in ``stats["work"]`` (slower: shadow
        queries run twice).

    Returns
    -------
    image : (height, width, 3) uint8
        sRGB-ish (gamma 2.2).
    stats : dict
        Ray counts per kind, cut-offs, total internal reflections, cache counters (``shadow_cache_hits``
        of ``shadow_rays``, ``primary_cache_hits`` of ``primary_rays``) and ``seconds`` per phase.

    Examples
    --------
    >>> import spacetrees as st
    >>> from spacetrees.whitted import render, whitted_scene
    >>> scene, materials, lights = whitted_scene(teapot_subdivisions=2, sphere_subdivisions=1)
    >>> accel = st.build(scene, "bvh")
    >>> image, stats = render(accel, st.Camera.default_for(scene, 32, 24), materials, lights, depth=3)
    >>> image.shape, stats["refracted_rays"] > 0, stats["reflected_rays"] > 0
    ((24, 32, 3), True, True)
    """
    from tqdm import tqdm

    scene = accel.scene
    materials = Materials(scene.names) if materials is None else materials
    if not isinstance(materials, Materials):
        raise TypeError(f"materials must be a spacetrees.whitted.Materials, got {type(materials).__name__}")
    if len(materials) != len(scene.names):
        raise ValueError(f"materials has {len(materials)} entries for the scene's {len(scene.names)} geometries")
    if lights is None:
        from .materials import PointLight

        up = np.asarray(scene.up or (0.0, 0.0, 1.0))
        lo, hi = scene.bounds
        lights = [PointLight(tuple(camera.eye + (np.linalg.norm(hi - lo) * 0.5) * up - 0.3 * camera.right))]
    lights = check_lights(lights)
    depth = check_int("depth", depth, 0, 64)
    spp = check_int("spp", spp, 1, 4096)
    min_weight = check_float("min_weight", min_weight, 0.0)
    check_choice("shadow_cache", shadow_cache, ("object", "triangle", "off"))
    if not isinstance(primary_cache, (bool, np.bool_)):
        raise TypeError(f"primary_cache must be a bool, got {type(primary_cache).__name__}")
    band = check_int("cache_band", cache_band, 1, 1 << 15)
    chunk_rays = check_int("chunk_rays", chunk_rays, 1)
    if background is not None:
        from .materials import _colour

        background = np.array(_colour(background, "background"))
    tracer = _Tracer(accel, camera, materials, lights, depth, min_weight, shadow_cache, bool(primary_cache), band,
                     threads, background, work)
    w, h = camera.width, camera.height
    rows_per_chunk = max(band, (max(1, chunk_rays // (w * spp)) // band) * band)
    image = np.zeros((h * w * spp, 3))
    rng = np.random.default_rng(seed)
    t_start = time.perf_counter()
    with tqdm(total=h, desc="whitted", unit="row", disable=not progress, leave=False) as bar:
        for r0 in range(0, h, rows_per_chunk):
            r1 = min(h, r0 + rows_per_chunk)
            O, D, pix = jittered_rays(camera, (r0, r1), spp, rng)
            sample = np.arange(r0 * w * spp, r1 * w * spp, dtype=np.int64)
            tracer.trace(O, D, pix, len(sample), image, sample)
            bar.update(r1 - r0)
    stats = tracer.stats
    stats["seconds"]["total"] = time.perf_counter() - t_start
    stats["shadow_cache_share"] = stats["shadow_cache_hits"] / max(1, stats["shadow_rays"])
    if tracer.work is not None:
        stats["work"] = {k: {"nodes": v[0], "tests": v[1]} for k, v in tracer.work.items()}
    stats["primary_cache_share"] = stats["primary_cache_hits"] / max(1, stats["primary_rays"])
    img = image.reshape(h, w, spp, 3).mean(axis=2)
    img = np.clip(img, 0, 1) ** (1 / 2.2)
    return (img * 255 + 0.5).astype(np.uint8), stats
