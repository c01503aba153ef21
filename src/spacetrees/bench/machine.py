"""The machine a bench ran on: CPU, cores, memory, library versions, thread settings and the source commit."""

from __future__ import annotations

import os
import platform
from pathlib import Path

import numpy as np


def machine_info(threads):
    """CPU, cores, library versions and thread settings of this run.

    Parameters
    ----------
    threads : int
        The thread count the run uses (recorded as ``threads``).

    Returns
    -------
    dict
    """
    import numba

    info = {"python": platform.python_version(), "platform": platform.platform(),
            "cpu": platform.processor() or platform.machine(), "cores": os.cpu_count()}
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
        with open("/proc/meminfo") as fh:
            info["memory_gib"] = round(int(fh.readline().split()[1]) / 2**20, 1)
    except OSError:
        pass
    try:
        info["cores_available"] = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        info["cores_available"] = os.cpu_count()
    from .. import __version__

    info.update(spacetrees=__version__, numpy=np.__version__, numba=numba.__version__,
                numba_num_threads=numba.config.NUMBA_NUM_THREADS, threads=threads)
    try:
        info["numba_threading_layer"] = numba.threading_layer()
    except ValueError:
        info["numba_threading_layer"] = None
    from importlib.metadata import PackageNotFoundError, version

    for pkg in ("embreex", "open3d", "trimesh"):
        try:
            info[pkg] = version(pkg)
        except PackageNotFoundError:
            info[pkg] = None
    info["git_commit"] = _git_commit()
    return info


def _git_commit():
    """The commit of the checkout this source file is in, None outside one."""
    try:
        import subprocess

        here = Path(__file__).resolve().parent
        return subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10).stdout.strip() or None
    except Exception:  # pragma: no cover
        return None
