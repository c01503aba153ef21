"""``spacetrees.bsp.boolean``: set operations of closed meshes as BSP solids, checked on volume and
surface area against manifold3d (trimesh.boolean's engine) and for a closed, outward-wound result."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from conftest import mesh_path
from hypothesis import given, settings
from hypothesis import strategies as hs

import spacetrees as st
from spacetrees.bsp import boolean

trimesh = pytest.importorskip("trimesh")
OPS = ("union", "intersection", "difference")
RTOL = 1e-6


def _scene(m):
    return st.Scene(np.asarray(m.vertices), np.asarray(m.faces))


def _box(center, size=2.0):
    return trimesh.creation.box(np.broadcast_to(np.asarray(size, float), (3,))).apply_translation(center)


def _reference(ma, mb, op):
    pytest.importorskip("manifold3d", reason="manifold3d (trimesh.boolean's engine) is needed for the reference")
    return getattr(trimesh.boolean, op)([ma, mb], engine="manifold")


def _check(ma, mb, op, manifold=True):
    out, info = boolean(_scene(ma), _scene(mb), op, info=True)
    ref = _reference(ma, mb, op)
    m = trimesh.Trimesh(out.vertices, out.faces, process=False)
    ref_vol = abs(float(ref.volume)) if len(ref.faces) else 0.0
    scale = max(abs(float(ma.volume)), abs(float(mb.volume)))
    if ref_vol <= 1e-9 * scale:
        # empty result (disjoint, touching): no triangles, or none enclosing volume
        assert abs(float(m.volume)) <= 1e-9 * scale if len(out.faces) else True
        return out
    assert len(out.faces)
    if manifold:
        assert info["closed"]
        assert m.is_watertight and m.is_winding_consistent
    assert abs(float(m.volume) - ref_vol) <= RTOL * ref_vol, (op, float(m.volume), ref_vol)
    assert abs(float(m.area) - float(ref.area)) <= RTOL * float(ref.area), (op, float(m.area), float(ref.area))
    assert float(m.volume) > 0  # wound outward
    return out


CASES = {
    "overlapping boxes": lambda: (_box((0, 0, 0)), _box((1, 1, 1))),
    "touching boxes": lambda: (_box((0, 0, 0)), _box((2, 0, 0))),
    "coplanar faces": lambda: (_box((0, 0, 0)), _box((1, 0, 0))),
    "same box": lambda: (_box((0, 0, 0)), _box((0, 0, 0))),
    "inside": lambda: (_box((0, 0, 0), 4.0), _box((0.3, 0.2, 0.1), 1.0)),
    "disjoint": lambda: (_box((0, 0, 0)), _box((5, 0, 0))),
    "edge touching": lambda: (_box((0, 0, 0)), _box((2, 2, 0))),
    "spheres": lambda: (trimesh.creation.icosphere(2), trimesh.creation.icosphere(2).apply_translation((0.7, 0.2, 0.1))),
    "sphere in box": lambda: (_box((0, 0, 0), 3.0), trimesh.creation.icosphere(2)),
    "torus and box": lambda: (trimesh.creation.torus(1.0, 0.3, 24, 12), _box((0.8, 0, 0), 1.0)),
    "sphere through torus": lambda: (trimesh.creation.torus(1.0, 0.3, 24, 12),
                                     trimesh.creation.icosphere(2, radius=0.5).apply_translation((1.0, 0, 0.1))),
}


@pytest.mark.parametrize("op", OPS)
@pytest.mark.parametrize("case", list(CASES))
def test_against_manifold(case, op):
    ma, mb = CASES[case]()
    # two boxes sharing an edge: their union is a solid whose boundary is not a manifold there
    _check(ma, mb, op, manifold=not (case == "edge touching" and op == "union"))


def test_known_volumes():
    a, b = _scene(_box((0, 0, 0))), _scene(_box((1, 1, 1)))
    vol = {}
    for op in OPS:
        out = boolean(a, b, op)
        vol[op] = trimesh.Trimesh(out.vertices, out.faces).volume
    assert vol["union"] == pytest.approx(15.0, rel=1e-12)
    assert vol["intersection"] == pytest.approx(1.0, rel=1e-12)
    assert vol["difference"] == pytest.approx(7.0, rel=1e-12)
    # coincident coplanar faces give one face: the union of two boxes sharing a face is a 4x2x2 box
    u = boolean(_scene(_box((0, 0, 0))), _scene(_box((2, 0, 0))), "union")
    assert trimesh.Trimesh(u.vertices, u.faces).area == pytest.approx(40.0, rel=1e-12)
    # and touching solids have an empty intersection
    assert boolean(_scene(_box((0, 0, 0))), _scene(_box((2, 0, 0))), "intersection").n_triangles == 0


@settings(max_examples=15, deadline=None)
@given(hs.lists(hs.integers(-2, 2), min_size=6, max_size=6), hs.lists(hs.integers(1, 3), min_size=6, max_size=6),
       hs.sampled_from(OPS))
def test_random_grid_boxes(pos, size, op):
    """Boxes on a half-unit grid: many coplanar, touching and edge-sharing faces."""
    ha, hb = np.array(size[:3], float) * 0.25, np.array(size[3:], float) * 0.25
    ca, cb = np.array(pos[:3], float) * 0.5, np.array(pos[3:], float) * 0.5
    ma = trimesh.creation.box(2 * ha).apply_translation(ca)
    mb = trimesh.creation.box(2 * hb).apply_translation(cb)
    # boxes meeting along an edge or at a corner only (touching on <= 1 dimension of overlap) may make
    # a union or difference whose boundary is not a manifold: check volume and area only there
    gap = np.abs(ca - cb) - (ha + hb)
    degenerate = int(np.sum(np.isclose(gap, 0.0))) >= 2 and bool(np.all(gap <= 1e-12))
    _check(ma, mb, op, manifold=not degenerate)


#: Decimation targets (open3d's quadric decimation) that leave each watertight shared mesh a clean
#: solid. The dragon at 2,000 triangles is not one: the decimation leaves a fold-over (two adjacent
#: triangles facing nearly opposite ways, the surface overlapping itself), where in and out are not
#: defined and the BSP solid and manifold3d disagree (6e-6 on volume).
TARGETS = {"armadillo.obj": 2000, "dragon.obj": 2500}


@functools.cache
def _decimated(name):
    o3d = pytest.importorskip("open3d", reason="open3d decimates the real meshes to a test size")
    om = o3d.io.read_triangle_mesh(str(mesh_path(name)))
    d = om.remove_duplicated_vertices().simplify_quadric_decimation(TARGETS[name])
    dm = trimesh.Trimesh(np.asarray(d.vertices), np.asarray(d.triangles))
    if not (dm.is_watertight and dm.is_winding_consistent and dm.volume > 0):
        pytest.skip(f"the decimated {name} is not closed")
    return dm


@pytest.mark.parametrize("op", OPS)
def test_real_mesh_shifted(op):
    """The armadillo (decimated to 2,000 triangles) against a shifted copy of itself: two curved
    surfaces crossing along long curves."""
    m = _decimated("armadillo.obj")
    s = m.scale
    _check(m, m.copy().apply_translation((0.3 * s, 0.1 * s, 0.05 * s)), op)


@pytest.mark.slow
@pytest.mark.parametrize("op", OPS)
@pytest.mark.parametrize("name", list(TARGETS))
def test_real_meshes(name, op):
    """Both watertight shared meshes against a shifted copy of themselves and a sphere through them
    (slow: the loading and decimation, not compilation, take the time)."""
    m = _decimated(name)
    s = m.scale
    _check(m, m.copy().apply_translation((0.3 * s, 0.1 * s, 0.05 * s)), op)
    _check(m, trimesh.creation.icosphere(2, radius=0.3 * s).apply_translation(m.centroid), op)


@pytest.mark.parametrize("op", OPS)
def test_far_from_the_origin(op):
    """Spheres moved 1e5 and 1e7 away: the same volume as at the origin (manifold3d's own result, measured
    about its centroid; through trimesh its result far away is off by 1e-4 at 1e5 and 0.1 at 1e7)."""
    from spacetrees.bsp._boolean import signed_volume

    a = trimesh.creation.icosphere(2)
    b = trimesh.creation.icosphere(2).apply_translation((0.7, 0.2, 0.1))
    ref = _reference(a, b, op)
    want = signed_volume(ref.vertices, ref.faces)
    for off in (1e5, 1e7):
        t = (off, -off, 0.5 * off)
        out, info = boolean(_scene(a.copy().apply_translation(t)), _scene(b.copy().apply_translation(t)), op, info=True)
        assert info["closed"]
        assert signed_volume(out.vertices, out.faces) == pytest.approx(want, rel=RTOL)


def test_errors():
    a = _scene(_box((0, 0, 0)))
    with pytest.raises(ValueError, match="op"):
        boolean(a, a, "xor")
    with pytest.raises(ValueError, match="op"):
        boolean(a, a, None)
    open_box = _box((0, 0, 0))
    open_mesh = st.Scene(np.asarray(open_box.vertices), np.asarray(open_box.faces)[:-1])
    with pytest.raises(ValueError, match=r"^a must be a closed"):
        boolean(open_mesh, a, "union")
    with pytest.raises(ValueError, match=r"^b must be a closed"):
        boolean(a, open_mesh, "union")
    inside_out = st.Scene(np.asarray(open_box.vertices), np.asarray(open_box.faces)[:, ::-1])
    with pytest.raises(ValueError, match=r"^b is wound inside out"):
        boolean(a, inside_out, "union")
    with pytest.raises(ValueError, match=r"^a must be a closed"):
        boolean(st.Scene(np.zeros((0, 3)), np.zeros((0, 3), int)), a, "union")
    with pytest.raises(TypeError, match=r"^a must be a spacetrees.Scene"):
        boolean(open_box, a, "union")


def test_unwelded_input():
    """A closed mesh given as a triangle soup (every triangle with its own vertices) is welded first."""
    m = _box((0, 0, 0))
    soup = st.Scene(np.asarray(m.vertices)[np.asarray(m.faces)].reshape(-1, 3), np.arange(36).reshape(12, 3))
    out = boolean(soup, _scene(_box((1, 1, 1))), "union")
    assert trimesh.Trimesh(out.vertices, out.faces).volume == pytest.approx(15.0, rel=1e-12)
