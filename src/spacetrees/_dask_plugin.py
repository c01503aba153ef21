"""The worker plugin that carries a structure to every Dask worker once (see :mod:`spacetrees._dask`).

Apart from :mod:`spacetrees._dask` because it needs ``distributed`` at import time (the plugin must
subclass ``WorkerPlugin``); it is imported only where a structure is shipped or looked up on a worker.
"""

from __future__ import annotations

from collections import Counter

from distributed import WorkerPlugin

#: Structures shipped to this process (a worker): token -> structure.
STORE: dict = {}
#: Copies of shipped structures received by this process (unpicklings, or reads of a structure
#: file), by shipment token (see :func:`spacetrees._dask.transfers`).
RECEIVED: Counter = Counter()


class Shipped(WorkerPlugin):
    """A structure on its way to the workers.

    Registered with the scheduler, it reaches every worker process once, including one that joins
    or is restarted later, and stays there under ``token`` for every task. Each unpickling (one per
    copy) is counted in :data:`RECEIVED`.
    """

    def __init__(self, obj, token):
        self.obj = obj
        self.token = token

    def __getstate__(self):
        return {"obj": self.obj, "token": self.token}

    def __setstate__(self, state):
        self.obj, self.token = state["obj"], state["token"]
        RECEIVED[self.token] += 1

    def setup(self, worker):
        STORE[self.token] = self.obj

    def teardown(self, worker):
        STORE.pop(self.token, None)
