"""Queries and renders on Dask: Dask arrays in, lazy Dask arrays out, image tiles on the workers.

One generic dispatcher, :func:`map_rows`, serves every query method whose arguments are arrays of
"rows" (rays, query points) with a fixed item shape: a method adds a two-line hook at its top::

    if _dask.is_lazy(origins, directions, tmin, tmax):
        return _dask.map_rows(self, "intersect", (origins, 1), (directions, 1), (tmin, 0), (tmax, 0), ...)

Each ``(value, item_ndim)`` pair names an argument and how many of its trailing axes make one row's
item (1 for a 3-vector, 0 for a per-ray scalar). The arguments are broadcast to a common row shape,
aligned to the chunks of the first Dask argument along the rows (the item axes in one chunk), and the
method runs once per chunk (:func:`dask.array.blockwise`; each output field is then taken out of the
chunk's result with :func:`dask.array.map_blocks`), so the result has the structure of the method's
own result (a ``Hits`` of Dask arrays, a bool Dask array, a ``(d, i)`` pair...) with the rows' chunks.
Its structure, dtypes and item shapes come from one call of the method on zero rows, on the client:
argument errors are raised there, at once, as on NumPy input.

The structure travels to each worker once: with a ``distributed`` client it is registered as a
worker plugin (:class:`spacetrees._dask_plugin.Shipped`) the first time it is queried there, so the
scheduler hands one copy to every worker process, also to one that joins or is restarted later, and
each task receives only a token naming that copy (a scattered future would not do: Dask's active
memory manager drops "extra" replicas, and a worker then fetches the structure again). :func:`ship`
with ``path=`` instead makes every worker process read a saved structure
(:meth:`spacetrees.Accelerator.save`) from a shared file once (a file that cannot be read there is a
``ValueError`` naming the file and the worker). :func:`transfers` counts the copies each worker
process received. Without a ``distributed`` client (Dask's local schedulers) the graph holds the
structure itself, shared in the process's memory. A worker that dies mid-job is replaced by its
nanny and its lost chunks re-run on the workers left (every one holds the structure), so the result
is complete and identical (the kernels are deterministic).

``dask`` and ``distributed`` are optional (``pip install -e ".[dask]"``); this module imports them
only when called.
"""

from __future__ import annotations

import functools
import importlib
import os
import uuid
import weakref

import numpy as np

#: Structures read from files in this process: path -> ((mtime_ns, size), structure).
_FROM_FILES: dict = {}
#: Where each structure has been shipped: structure -> {client id: handle}.
_SHIPPED = weakref.WeakKeyDictionary()
#: The loader of saved structures, imported on first use (so that this module imports no structure).
_LOADER = "spacetrees.accel:load_structure"


def is_lazy(*values):
    """True when any of ``values`` is a Dask collection (without importing Dask)."""
    return any(hasattr(v, "__dask_graph__") for v in values)


def _require():
    try:
        import dask.array as da
    except ImportError as exc:  # pragma: no cover - only without the extra
        raise ImportError('Dask input needs dask: pip install "spacetrees[dask]"') from exc
    return da


def _current_client():
    """The ``distributed`` client that Dask's current scheduler computes on, or None (a local scheduler)."""
    try:
        from dask.base import get_scheduler
        from distributed import Client
    except ImportError:  # pragma: no cover - only without distributed
        return None
    owner = getattr(get_scheduler(), "__self__", None)
    return owner if isinstance(owner, Client) else None


# ---------------------------------------------------------------------- shipping the structure
class _Registered:
    """What each task receives for a shipped structure: the token of its copy on the worker."""

    __slots__ = ("token",)

    def __init__(self, token):
        self.token = token

    def __getstate__(self):
        return self.token

    def __setstate__(self, state):
        self.token = state

    def resolve(self):
        from ._dask_plugin import STORE

        try:
            return STORE[self.token]
        except KeyError:
            raise RuntimeError(f"spacetrees: {_where()} holds no copy of structure {self.token} "
                               "(was the client that shipped it closed?)") from None


class _SavedFile:
    """A structure that each worker process reads from ``path`` once (then keeps in memory)."""

    __slots__ = ("path", "token")

    def __init__(self, path, token):
        self.path = path
        self.token = token

    def __getstate__(self):
        return self.path, self.token

    def __setstate__(self, state):
        self.path, self.token = state

    def resolve(self):
        from ._dask_plugin import RECEIVED

        try:
            st = os.stat(self.path)
            stamp = (st.st_mtime_ns, st.st_size)
            cached = _FROM_FILES.get(self.path)
            if cached is not None and cached[0] == stamp:
                return cached[1]
            module, name = _LOADER.split(":")
            obj = getattr(importlib.import_module(module), name)(self.path)
        except Exception as exc:
            raise ValueError(
                f"spacetrees: {_where()} cannot read the structure file {self.path!r}: {type(exc).__name__}: {exc}"
            ) from exc
        _FROM_FILES[self.path] = (stamp, obj)
        RECEIVED[self.token] += 1
        return obj


def _where():
    try:
        from distributed import get_worker

        return f"worker {get_worker().address}"
    except (ImportError, ValueError):
        return "this process"


def ship(obj, client=None, *, path=None):
    """Send ``obj`` (a structure, a ``KDTree``...) to every worker of ``client`` once, for later queries.

    Queries with Dask input call this themselves on first use; call it to choose the file route or
    to ship ahead of time. The copy stays on the workers while ``client`` lives (or until
    :func:`forget`).

    Parameters
    ----------
    obj : Accelerator or neighbors.KDTree
    client : distributed.Client, optional
        Default: the current client.
    path : str or path-like, optional
        A file written by ``obj.save(path)`` that every worker can read (a shared file system): each
        worker process reads it once instead of receiving a copy.

    Returns
    -------
    handle
        What each task receives (the token of the workers' copy, or the file reference).
    """
    client = client or _current_client()
    if client is None:
        raise ValueError("ship needs a distributed client (none given and none active)")
    token = uuid.uuid4().hex
    if path is not None:
        handle = _SavedFile(os.path.abspath(os.fspath(path)), token)
    else:
        from ._dask_plugin import Shipped

        client.register_plugin(Shipped(obj, token), name=f"spacetrees-{token}")
        handle = _Registered(token)
    _SHIPPED.setdefault(obj, {})[client.id] = (handle, token)
    return handle


def forget(obj, client=None):
    """Drop the workers' copies of ``obj`` (shipped with :func:`ship`); a later query ships it again."""
    client = client or _current_client()
    known = _SHIPPED.get(obj, {}).pop(client.id, None) if client is not None else None
    if known is not None and not isinstance(known[0], _SavedFile):
        client.unregister_worker_plugin(f"spacetrees-{known[1]}")


def _handle(obj, client):
    """The handle of ``obj`` on ``client`` (shipping it on first use); ``obj`` itself without a client."""
    if client is None:
        return obj
    known = _SHIPPED.get(obj, {}).get(client.id)
    return known[0] if known is not None else ship(obj, client)


def _resolve(handle):
    return handle.resolve() if isinstance(handle, (_Registered, _SavedFile)) else handle


def _received(dask_worker=None):
    from ._dask_plugin import RECEIVED

    return dict(RECEIVED)


def transfers(obj, client=None):
    """How many copies of ``obj`` each worker process received (as a plugin, or read from its file).

    Returns
    -------
    dict
        Worker address -> copies (1 everywhere when the structure travelled once per worker; a
        worker that never ran a task of a file-shipped structure has 0).
    """
    client = client or _current_client()
    known = _SHIPPED.get(obj, {}).get(client.id)
    if known is None:
        return {}
    token = known[1]
    return {w: counts.get(token, 0) for w, counts in client.run(_received).items()}


# ---------------------------------------------------------------------- the dispatcher
def _flatten(result):
    """Leaves of a (nested) tuple / NamedTuple of arrays, and a function that rebuilds it."""
    if isinstance(result, tuple):
        parts = [_flatten(r) for r in result]
        sizes = [len(p[0]) for p in parts]
        leaves = [leaf for p in parts for leaf in p[0]]

        def rebuild(values, parts=parts, sizes=sizes, kind=type(result)):
            out, at = [], 0
            for (_, sub), n in zip(parts, sizes):
                out.append(sub(values[at:at + n]))
                at += n
            return kind(*out) if hasattr(kind, "_fields") else kind(out)

        return leaves, rebuild
    return [result], lambda values: values[0]


def _worker_threads():
    try:
        from distributed import get_worker

        return get_worker().state.nthreads
    except (ImportError, ValueError, AttributeError):
        return None


def _run_block(handle, *blocks, method, kwargs, threads_arg, layout, constants):
    """One chunk: the method on the chunk's rows; returns the tuple of its result's leaves."""
    obj = _resolve(handle)
    kwargs = dict(kwargs)
    if threads_arg and kwargs.get(threads_arg) is None:
        kwargs[threads_arg] = _worker_threads()  # a worker's own threads (None: the local default)
    it_blocks, it_const = iter(blocks), iter(constants)
    args = [next(it_blocks) if is_block else next(it_const) for is_block in layout]
    leaves, _ = _flatten(getattr(obj, method)(*args, **kwargs))
    return tuple(np.asarray(leaf) for leaf in leaves)


def _token(obj, method, kwargs, constants, pairs):
    from dask.base import tokenize

    return tokenize(id(obj), method, kwargs, constants, *pairs[::2])


def _leaf(part, k):
    return part[k]


def map_rows(obj, method, *args, threads_arg="threads", **kwargs):
    """Run ``obj.method`` chunk by chunk over Dask arrays of rows; returns its result of lazy Dask arrays.

    Parameters
    ----------
    obj : object
        The structure (shipped to each worker once, see :func:`ship`).
    method : str
        Name of the query method; it must accept NumPy rows and return an array or a (named) tuple
        of arrays whose leading axes are the rows' shape.
    *args : (value, int)
        The method's positional arguments and their item ndim (trailing axes per row). Dask arrays
        and NumPy arrays with rows are aligned; a value with no row axes is passed to every chunk.
    threads_arg : str or None
        Keyword that sets the method's thread count; when it is None, a worker's thread count is used.
    **kwargs
        Passed to every chunk unchanged.

    Returns
    -------
    The method's result structure with a Dask array in place of every array.
    """
    da = _require()
    values = [v for v, _ in args]
    shapes = [tuple(np.shape(v)) for v in values]
    row_shapes = [s[: max(len(s) - nd, 0)] for s, (_, nd) in zip(shapes, args)]
    try:
        rows = np.broadcast_shapes(*row_shapes)
    except ValueError:
        raise ValueError(f"arguments of row shapes {row_shapes} do not broadcast together") from None
    scalar = rows == ()
    if scalar:
        rows = (1,)
    lazy = [is_lazy(v) or (rs != () and not scalar) for v, rs in zip(values, row_shapes)]
    # the result's structure, dtypes and item shapes from zero rows (this also validates the arguments)
    samples = [
        np.zeros((0,) + s[len(rs):], v.dtype if hasattr(v, "dtype") else np.asarray(v).dtype) if lz else v
        for v, s, rs, lz in zip(values, shapes, row_shapes, lazy)
    ]
    sample_kwargs = dict(kwargs)
    if threads_arg and threads_arg in sample_kwargs:
        sample_kwargs[threads_arg] = None
    leaves, rebuild = _flatten(getattr(obj, method)(*samples, **sample_kwargs))
    leaves = [np.asarray(leaf) for leaf in leaves]
    # align the row arguments: broadcast to the rows, in the chunks of the first Dask argument
    arrays, lead = [], None
    for v, s, rs, lz in zip(values, shapes, row_shapes, lazy):
        if not lz:
            continue
        a = v if is_lazy(v) else da.from_array(np.asarray(v), chunks=-1)
        if a.shape[: len(rows)] != rows:
            item = s[len(rs):]
            a = da.broadcast_to(a.reshape((1,) * (len(rows) - len(rs)) + a.shape), rows + item)
        if lead is None and is_lazy(v):
            lead = a
        arrays.append(a)
    chunks = (lead if lead is not None else arrays[0]).chunks[: len(rows)]
    arrays = [a.rechunk(chunks + (-1,) * (a.ndim - len(rows))) for a in arrays]
    handle = _handle(obj, _current_client())
    row_index = tuple(f"r{k}" for k in range(len(rows)))
    pairs = []
    for k, a in enumerate(arrays):
        pairs += [a, row_index + tuple(f"i{k}_{j}" for j in range(a.ndim - len(rows)))]
    constants = [v for v, lz in zip(values, lazy) if not lz]
    block = functools.partial(_run_block, method=method, kwargs=kwargs, threads_arg=threads_arg, layout=lazy,
                              constants=constants)
    parts = da.blockwise(
        block, row_index, handle, None, *pairs, dtype=object, concatenate=True,
        meta=np.empty((0,) * len(rows), object), name=f"spacetrees-{method}-" + _token(obj, method, kwargs, constants, pairs),
    )
    out = []
    for k, leaf in enumerate(leaves):
        extra = leaf.shape[1:]
        field = parts.map_blocks(
            _leaf, k, dtype=leaf.dtype, chunks=parts.chunks + tuple((e,) for e in extra),
            new_axis=list(range(len(rows), len(rows) + len(extra))) or None,
            meta=np.empty((0,) * (len(rows) + len(extra)), leaf.dtype),
        )
        out.append(field[0] if scalar else field)
    return rebuild(out)


# ---------------------------------------------------------------------- rendering in tiles
def client(address=None, *, n_workers=None, threads_per_worker=1):
    """A ``distributed`` client: to the scheduler at ``address``, or to a new ``LocalCluster``.

    Parameters
    ----------
    address : str, optional
        Scheduler address (``tcp://host:8786``); None or ``"local"`` starts a ``LocalCluster`` on this
        machine with ``n_workers`` worker processes (default: one per core) of ``threads_per_worker``
        threads each.

    Returns
    -------
    distributed.Client
    """
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - only without the extra
        raise ImportError('Dask needs distributed: pip install "spacetrees[dask]"') from exc
    if address in (None, "local"):
        n = n_workers or os.cpu_count() or 1
        cluster = LocalCluster(n_workers=n, threads_per_worker=threads_per_worker, processes=True,
                               dashboard_address=":0")
        return Client(cluster)
    return Client(address)


def close(client, address=None):
    """Close ``client``, and the ``LocalCluster`` that :func:`client` started for it (``address`` None or "local")."""
    cluster = client.cluster if address in (None, "local") else None
    client.close()
    if cluster is not None:
        cluster.close()


def describe(client):
    """``"N workers x T threads at ADDRESS"`` for a client."""
    info = client.scheduler_info()
    workers = info.get("workers", {})
    threads = sorted({w.get("nthreads", 0) for w in workers.values()})
    t = "/".join(str(x) for x in threads) or "0"
    return f"{len(workers)} workers x {t} thread{'' if t == '1' else 's'} at {client.scheduler.address}"


def _render_band(band_fn, handle, camera, r0, r1, kwargs):
    kwargs = dict(kwargs)
    if kwargs.get("threads") is None:
        kwargs["threads"] = _worker_threads()
    return band_fn(_resolve(handle), camera, r0, r1, **kwargs)


def render_tiles(band_fn, accel, camera, client, tile_rows, kwargs):
    """Render ``camera``'s image in bands of ``tile_rows`` rows on the workers and stitch them.

    ``band_fn(accel, camera, r0, r1, **kwargs)`` renders rows ``r0:r1`` and returns ``(image rows, stats)``;
    the structure is shipped once (:func:`ship`). Returns the stitched image and the summed stats.
    """
    handle = _handle(accel, client)
    h = camera.height
    bands = [(r, min(h, r + tile_rows)) for r in range(0, h, tile_rows)]
    futures = [client.submit(_render_band, band_fn, handle, camera, r0, r1, kwargs, pure=False) for r0, r1 in bands]
    parts = client.gather(futures)
    image = np.concatenate([p[0] for p in parts], axis=0)
    stats = {"tiles": len(bands), "seconds": {}, "transfers": transfers(accel, client)}
    for _, s in parts:
        for key, value in s.items():
            if key == "seconds":
                for k, x in value.items():
                    stats["seconds"][k] = stats["seconds"].get(k, 0.0) + x
            else:
                stats[key] = stats.get(key, 0) + value
    return image, stats
