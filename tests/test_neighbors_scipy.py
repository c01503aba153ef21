"""scipy's own test file for its k-d trees (``scipy/spatial/tests/test_kdtree.py`` of the installed
scipy, not copied here), run with its two class names bound to :mod:`spacetrees.neighbors`.

The file is imported while ``scipy.spatial.KDTree`` and ``scipy.spatial.cKDTree`` name our class (the
latter through an empty subclass called ``cKDTree``, because the file names the test classes it
generates after the class's ``__name__``), so its
``from scipy.spatial import KDTree, ..., cKDTree`` and every class it generates use ours; the tests it
defines are re-exported into this module for pytest to collect. The tests that look at scipy-private
internals (or at the one documented difference, KDTree's default ``leafsize``) are expected to fail and
are marked with the reason. Set ``SPACETREES_SCIPY_KDTREE_TESTS=0`` to skip the whole file.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import pytest

if os.environ.get("SPACETREES_SCIPY_KDTREE_TESTS", "1") == "0":
    pytest.skip("SPACETREES_SCIPY_KDTREE_TESTS=0", allow_module_level=True)

scipy_spatial = pytest.importorskip("scipy.spatial")
scipy_tests = pytest.importorskip("scipy.spatial.tests")

from spacetrees.neighbors import KDTree  # noqa: E402

PATH = Path(scipy_tests.__file__).resolve().parent / "test_kdtree.py"
if not PATH.exists():  # pragma: no cover - scipy installed without its tests
    pytest.skip(f"{PATH} not found", allow_module_level=True)

#: Tests that read scipy-private internals or differ by design: name prefix -> reason.
EXPECTED_FAILURES = {
    "test_ckdtree_view": "checks isinstance(node, scipy.spatial._ckdtree.cKDTreeNode), scipy's own C++ node class",
    "test_kdtree_attributes": "expects scipy KDTree's default leafsize 10; spacetrees' KDTree is cKDTree (16)",
    # scipy's KDTree returns a NumPy integer for one query point and k = 1, its cKDTree a Python int;
    # one class cannot do both: spacetrees returns np.intp (KDTree's behaviour)
    "Test_vectorization_cKDTree": "expects a Python int index for one query point (scipy's KDTree gives np.intp)",
}


class cKDTree(KDTree):
    """Our KDTree under the name ``cKDTree`` (importable, so that its trees pickle)."""


def _load():
    spec = importlib.util.spec_from_file_location("_scipy_test_kdtree_on_spacetrees", PATH)
    module = importlib.util.module_from_spec(spec)
    saved = scipy_spatial.KDTree, scipy_spatial.cKDTree
    # the file names its generated test classes after ``cls.__name__``: a subclass only renames
    scipy_spatial.KDTree = KDTree
    scipy_spatial.cKDTree = cKDTree
    try:
        spec.loader.exec_module(module)
    finally:
        scipy_spatial.KDTree, scipy_spatial.cKDTree = saved
    return module


#: Run in the worker of test_neighbors.py (``--dist loadgroup``), which compiles the same kernels.
_GROUP = pytest.mark.xdist_group(__name__.rsplit(".", 1)[-1].replace("_scipy", ""))


def _grouped(obj):
    if isinstance(obj, type):
        for klass in obj.__mro__:
            for key, fn in vars(klass).items():
                if key.startswith("test") and callable(fn):
                    _GROUP(fn)
        return obj
    return _GROUP(obj) if callable(obj) and obj.__name__.startswith("test") else obj


_module = _load()
for _name, _obj in vars(_module).items():
    if _name.startswith(("test_", "Test")) or _name in ("kdtree_type",):
        reason = next((why for key, why in EXPECTED_FAILURES.items() if _name.startswith(key)), None)
        _obj = _grouped(_obj)
        if reason is not None and _name == "Test_vectorization_cKDTree":
            _obj.test_single_query = pytest.mark.xfail(reason=reason, strict=True)(_obj.test_single_query)
        elif reason is not None:
            _obj = pytest.mark.xfail(reason=reason, strict=True)(_obj)
        globals()[_name] = _obj
