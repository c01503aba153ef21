"""Property-based tests (Hypothesis): random small scenes and rays, every structure against brute."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hst

import spacetrees as st
from conftest import STRUCTURES, assert_agree

coords = hst.sampled_from([0.0, -0.0, 0.25, 0.5, 1.0, -1.0, 0.125, 2.0, 1e-3, 3.0])


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    tri=hst.lists(hst.tuples(*[coords] * 9), min_size=0, max_size=30),
    rays=hst.lists(hst.tuples(*[coords] * 6), min_size=1, max_size=40),
    dtype=hst.sampled_from(["float32", "float64"]),
)
def test_random_scenes_on_a_lattice(tri, rays, dtype):
    """Lattice coordinates make shared edges, coplanar and degenerate triangles, and rays through
    vertices and along faces very likely."""
    t = np.array(tri, float).reshape(-1, 3)
    scene = st.Scene(t, np.arange(len(t)).reshape(-1, 3))
    r = np.array(rays, float)
    o, d = r[:, :3], r[:, 3:]
    oracle = st.build(scene, "brute", dtype=dtype)
    for name in STRUCTURES:
        accel = st.build(scene, name, dtype=dtype)
        assert_agree(accel, oracle, o, d, rtol=1e-5 if dtype == "float32" else 1e-12, what=f"{name} lattice rays")
