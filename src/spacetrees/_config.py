"""Numba options for every compiled kernel of spacetrees, in one place.

Kernels are compiled with ``cache=True`` so that the second import of the package costs no compile
time, ``nogil=True`` so that callers may run queries from several Python threads, and the NumPy error
model so that ``1/0.0`` is ``inf`` (the slab test relies on IEEE semantics) instead of raising.
``parallel=True`` is only used on the outer loop over rays or queries (see :func:`parallel_kernel`).

Set ``SPACETREES_NUMBA_CACHE=0`` to compile without the on-disk cache (for debugging).
"""

from __future__ import annotations

import os
import re
import warnings

import numba
from numba.core.errors import NumbaPerformanceWarning

CACHE = os.environ.get("SPACETREES_NUMBA_CACHE", "1") != "0"

_COMMON = dict(cache=CACHE, nogil=True, error_model="numpy", boundscheck=False, fastmath=False)

# (chunk kernels hold no parallel loop on purpose: the warning that says so is noise)
warnings.filterwarnings("ignore", message=r"\s*The keyword argument 'parallel=True' was specified but no transformation",
                        category=NumbaPerformanceWarning)


def _sources_digest(folder, recursive):
    """sha256 of the ``.py`` files below ``folder`` (names and contents)."""
    import hashlib

    h = hashlib.sha256()
    for root, dirs, files in os.walk(folder):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__") if recursive else []
        for name in sorted(files):
            if name.endswith(".py"):
                path = os.path.join(root, name)
                h.update(os.path.relpath(path, folder).encode())
                with open(path, "rb") as f:
                    h.update(f.read())
    return h.digest()


def _install_cache_stamps():
    """Make a cached kernel stale when a kernel it may inline from another file changes.

    Numba keys a kernel's disk cache on the contents of the file that defines it, but a kernel also holds
    the machine code of every function inlined into it (``inline="always"``, e.g. the ray/triangle test of
    ``_kernels/triangles.py`` in every traversal). So after an edit of ``_kernels/`` alone, an unchanged
    traversal file would load the old inlined test from its cache. For spacetrees' own files the cache
    stamp is extended here by a digest of ``_kernels/``, ``_config.py``, the defining file's own folder
    and the sibling folders it imports from (``from ..bvh._traverse import ...``): the modules a kernel
    can inline from. Uses Numba's cache-locator classes; when their names or
    shape differ (another Numba version), nothing is changed.
    """
    try:
        from numba.core import caching
    except ImportError:  # pragma: no cover
        return
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    classes = getattr(impl, "_locator_classes", None)
    if not isinstance(classes, list) or getattr(impl, "_spacetrees_stamps", False):
        return
    package = os.path.dirname(os.path.abspath(__file__))
    import hashlib

    with open(os.path.abspath(__file__), "rb") as f:
        common = _sources_digest(os.path.join(package, "_kernels"), True) + hashlib.sha256(f.read()).digest()
    digests = {}

    def folder_digest(folder):
        if folder not in digests:
            digests[folder] = _sources_digest(folder, False)
        return digests[folder]

    def stamp_of(py_file):
        py_file = os.path.abspath(py_file)
        folder = os.path.dirname(py_file)
        parts = [common, folder_digest(folder)]
        with open(py_file, encoding="utf-8", errors="replace") as f:
            others = set(re.findall(r"^from \.\.(\w+)", f.read(), re.M))  # sibling folders it imports from
        for name in sorted(others):
            other = os.path.join(package, name)
            if os.path.isdir(other) and name != "_kernels":
                parts.append(folder_digest(other))
        return b"".join(parts)

    def inside(py_file):
        try:
            return os.path.commonpath([package, os.path.abspath(py_file)]) == package
        except ValueError:
            return False

    def stamped(base):
        class Stamped(base):
            def get_source_stamp(self):
                return (super().get_source_stamp(), stamp_of(self._py_file))

            @classmethod
            def from_function(cls, py_func, py_file):
                if not inside(py_file):
                    return None
                return super().from_function(py_func, py_file)

        Stamped.__name__ = Stamped.__qualname__ = "Spacetrees" + base.__name__.lstrip("_")
        return Stamped

    bases = [c for c in classes if "_py_file" in getattr(getattr(c, "__init__", None), "__code__", compile("", "", "exec")).co_names]
    if not bases:
        return
    impl._locator_classes = [stamped(c) for c in bases] + classes
    impl._spacetrees_stamps = True


if CACHE:
    _install_cache_stamps()


def _rewrite(owner, name, *edits):
    """Replace ``owner.name`` (a function, or a method when ``owner`` is a class) by a copy compiled from
    its source with each edit ``(old, new, count)`` made (``old`` must occur ``count`` times), in the
    namespace of its module; every already imported module that bound the original function by name
    gets the copy too. Returns False, changing nothing, when the source differs from what is expected."""
    import inspect
    import sys
    import textwrap

    fn = getattr(owner, name)
    if getattr(fn, "_spacetrees_patched", False):
        return True
    module = sys.modules[fn.__module__]
    src = textwrap.dedent(inspect.getsource(fn))
    for old, new, count in edits:
        if src.count(old) != count:
            return False
        src = src.replace(old, new)
    namespace = {}
    exec(compile(src, module.__file__, "exec"), module.__dict__, namespace)
    patched = namespace[name]
    patched._spacetrees_patched = True
    setattr(owner, name, patched)
    if inspect.isclass(owner):
        return True
    for other in list(sys.modules.values()):
        if getattr(other, "__name__", "").startswith("numba") and getattr(other, name, None) is fn:
            setattr(other, name, patched)
    return True


def _install_faster_compiles():
    """Two rewrites of Numba's compiler passes that make the same IR with less copying.

    * IR-level inlining (``inline="always"``, every :func:`inline_kernel`): ``InlineWorker.inline_ir``
      deep-copies the callee's blocks one at a time, each with its own copy of the function's variable
      scope (every variable of the function), twice per inlined call, so its cost grows with blocks x
      variables; it dominated the compile of the big walks. Here the blocks dictionary is copied with
      one ``copy.deepcopy``: one copy of the scope, shared by the copied blocks as it is in the callee's
      own IR.
    * Copy propagation (the parallel pipeline of :func:`chunk_kernel` and :func:`parallel_kernel`):
      ``ir_utils.copy_propagate`` deep-copies its ``{block: set of (name, name)}`` state on every
      iteration; a copy of the sets is the same value.
    * Array analysis (same pipeline): the equivalence sets' ``clone`` deep-copies ``{name: index}`` and
      ``{index: [names]}``, whose keys and items are strings, ints and tuples of them (checked on every
      clone of the octree, BVH and k-d tree kernels); copying the dictionary and the lists is the same.

    Measured on a 2-core EPYC, fresh cache, two processes side by side: the octree's closest-hit kernel
    52.7 s instead of 70.0 s, the BVH's query kernel 172 s instead of 214 s (load 7); the machine code
    compared equal (only generated symbol names differ). Each rewrite applies only where Numba's source
    is the expected one (else nothing is changed); ``SPACETREES_FAST_COMPILE=0`` turns them off.
    """
    if os.environ.get("SPACETREES_FAST_COMPILE", "1") == "0":
        return
    try:
        from numba.core import inline_closurecall, ir_utils

        _rewrite(inline_closurecall.InlineWorker, "inline_ir",
                 ("        for block_label, block in the_ir.blocks.items():\n"
                  "            new_block = copy.deepcopy(the_ir.blocks[block_label])\n"
                  "            kernel_copy.blocks[block_label] = new_block\n",
                  "        kernel_copy.blocks.update(copy.deepcopy(the_ir.blocks))\n", 1))
        _rewrite(ir_utils, "copy_propagate",
                 ("new_point = copy.deepcopy(out_copies)", "new_point = {_b: set(_c) for _b, _c in out_copies.items()}", 2))
        from numba.parfors import array_analysis

        for cls in (array_analysis.EquivSet, array_analysis.ShapeEquivSet, array_analysis.SymbolicEquivSet):
            if "clone" in cls.__dict__:
                _rewrite(cls, "clone", ("obj_to_ind=copy.deepcopy(self.obj_to_ind),", "obj_to_ind=dict(self.obj_to_ind),", 1),
                         ("ind_to_obj=copy.deepcopy(self.ind_to_obj),",
                          "ind_to_obj={_i: list(_o) for _i, _o in self.ind_to_obj.items()},", 1))
    except Exception:  # pragma: no cover - Numba's internals differ: keep its own code
        return


def _install_on_first_compile():
    """Apply :func:`_install_faster_compiles` when Numba first compiles something in this process (its
    ``numba:compile`` event fires before the pipeline runs), not at import: the inlining module it
    rewrites costs ~75 ms to import, which a run that loads every kernel from the disk cache never pays."""
    if os.environ.get("SPACETREES_FAST_COMPILE", "1") == "0":
        return
    try:
        from numba.core import event
    except ImportError:  # pragma: no cover
        return

    class _FirstCompile(event.Listener):
        done = False

        def on_start(self, ev):
            if not _FirstCompile.done:
                _FirstCompile.done = True
                _install_faster_compiles()

        def on_end(self, ev):
            pass

    event.register("numba:compile", _FirstCompile())


_install_on_first_compile()

#: Rays are processed in chunks of this many per parallel task, so that per-task scratch memory
#: (traversal stacks) is allocated once per chunk instead of once per ray.
RAY_CHUNK = 64


def kernel(fn):
    """Compile ``fn`` as a serial kernel (``@njit`` with the project's options)."""
    return numba.njit(**_COMMON)(fn)


def inline_kernel(fn):
    """Compile ``fn`` as a small kernel that is inlined into its callers at the Numba IR level.

    Numba compiles every ``@njit`` function on its own and LLVM does not reliably inline them across
    those boundaries; for the per-ray primitives (ray/box and ray/triangle tests) the call overhead
    costs up to half of the traversal time, so they are inlined into each traversal kernel.
    """
    return numba.njit(inline="always", **_COMMON)(fn)


def parallel_kernel(fn):
    """Compile ``fn`` as a kernel whose outer ``prange`` loop runs in parallel."""
    return numba.njit(parallel=True, **_COMMON)(fn)


def chunk_kernel(fn):
    """Compile ``fn`` as a serial kernel over a range of rays, with Numba's parallel pipeline but no
    parallel loop of its own (nothing for Numba to split; :func:`run_in_threads` runs the ranges).

    Used for walks with inlined helpers: the parallel pipeline's copy propagation removes the copies of
    array arguments that IR-level inlining makes, whose reference counting (an atomic increment and
    decrement per inlined call, per ray and per node, left in place by a plain :func:`kernel`) made the
    k-d tree's walks 1.6-5x slower. The body must fill scratch arrays with loops, not array
    expressions, which that pipeline would turn into parallel loops of their own. Compiling it costs
    about what the serial body costs, not the ~3x of a ``prange`` kernel (no outlined gufunc).
    """
    return numba.njit(parallel=True, **_COMMON)(fn)


def set_threads(threads):
    """Set the number of Numba threads for the next query; returns the previous count.

    Parameters
    ----------
    threads : int or None
        ``None`` keeps the current setting. Values above the number of cores Numba was started with
        are clipped.
    """
    previous = numba.get_num_threads()
    if threads is None:
        return previous
    if isinstance(threads, bool) or not isinstance(threads, (int,)) or threads < 1:
        raise ValueError(f"threads must be a positive int or None, got {threads!r}")
    numba.set_num_threads(min(int(threads), numba.config.NUMBA_NUM_THREADS))
    return previous


def run_in_threads(part, n, threads=None, min_rows=1):
    """Run ``part(a, b)`` over ``[0, n)`` split into one contiguous range per thread.

    For serial (``nogil``) kernels whose parallel twin would cost more to compile than it saves: the
    ranges run on a thread pool of ``threads`` workers (``None``: Numba's current thread count), or
    inline when one worker is enough (``n < 2 * min_rows``).
    """
    from concurrent.futures import ThreadPoolExecutor

    workers = numba.get_num_threads() if threads is None else int(threads)
    workers = max(1, min(workers, n // max(1, min_rows)))
    if workers == 1:
        if n:
            part(0, n)
        return
    cuts = [n * k // workers for k in range(workers + 1)]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        list(pool.map(part, cuts[:-1], cuts[1:]))
