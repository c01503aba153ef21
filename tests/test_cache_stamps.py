"""The disk cache of a kernel goes stale when a kernel-layer file it may inline from changes."""

import os

import pytest

from spacetrees import _config


def _locator(dispatcher):
    cache = getattr(dispatcher, "_cache", None)
    impl = getattr(cache, "_impl", None)
    return getattr(impl, "_locator", None)


def test_cache_stamp_covers_the_kernel_layer_and_imported_folders():
    from numba.core import caching

    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    if not _config.CACHE or not getattr(impl, "_spacetrees_stamps", False):
        pytest.skip("caching is off, or this Numba's cache locators are not of the expected shape")
    from spacetrees.bsp._merge import _find
    from spacetrees.painter._raster import paint

    package = os.path.dirname(os.path.abspath(_config.__file__))
    kernels = _config._sources_digest(os.path.join(package, "_kernels"), True)
    bsp = _config._sources_digest(os.path.join(package, "bsp"), False)
    painter = _config._sources_digest(os.path.join(package, "painter"), False)
    loc = _locator(_find)
    assert type(loc).__name__.startswith("Spacetrees")
    stamp = loc.get_source_stamp()
    assert kernels in stamp[1] and bsp in stamp[1] and painter not in stamp[1]
    stamp = _locator(paint).get_source_stamp()  # painter/_raster.py inlines bsp/_traverse.py's walk
    assert kernels in stamp[1] and bsp in stamp[1] and painter in stamp[1]


def test_digest_changes_with_content(tmp_path):
    (tmp_path / "a.py").write_text("x = 1\n")
    before = _config._sources_digest(str(tmp_path), False)
    (tmp_path / "a.py").write_text("x = 2\n")
    assert _config._sources_digest(str(tmp_path), False) != before
    (tmp_path / "notes.txt").write_text("not source")
    assert _config._sources_digest(str(tmp_path), False) == _config._sources_digest(str(tmp_path), False)
