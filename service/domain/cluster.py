"""Monte Carlo chunks on dask.distributed: local worker processes, or a cluster the user runs.

``Cluster.local()`` starts a ``distributed.LocalCluster`` of one single-threaded worker process per core;
``Cluster.connect("tcp://host:8786")`` joins a scheduler started by hand (README, "Tuning at scale").  Either
runs sim/studies/robustness.py's chunks (``run_chunk``): each chunk draws its robots from the estimate's seed and its
own index, so a result is the same bit for bit however many workers ran it, and the same as the estimate run
here without Dask.  A worker runs its chunk on one thread (numba's threads set to 1 inside the task: the
worker processes are the parallelism); numba's compiled code comes from each machine's on-disk cache after its
first compile.  A task whose worker is lost is run again elsewhere (Dask reschedules it; ``retries`` covers a
task that raised), never counted twice or dropped: results are gathered by chunk.
"""
from __future__ import annotations

import os
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from sim.control.balance import BalanceDesign
from sim.physics.params import PhysicalParams
from sim.studies.autotune import Cancelled
from sim.studies.robustness import Chunk, Robustness, Spread, chunks, run_chunk, summarize

RETRIES = 3
DEATH_TIMEOUT = 5.0         # s
ChunkResult = tuple[np.ndarray, np.ndarray, np.ndarray]


def _run_chunk_on_one_thread(design: BalanceDesign, chunk: Chunk, duration: float, spread: Spread,
                             p: PhysicalParams | None) -> ChunkResult:
    import numba
    numba.set_num_threads(1)                     # the workers are the parallelism: one core each
    return run_chunk(design, chunk, duration, spread, p)


def _warm() -> int:
    from sim.studies.warmup import warm_up
    warm_up()
    return os.getpid()


class Cluster:
    def __init__(self, client: Any, cluster: Any = None) -> None:
        self.client, self._cluster = client, cluster

    @classmethod
    def local(cls, workers: int | None = None) -> Cluster:
        """A LocalCluster of ``workers`` (default: one per core) single-threaded worker processes."""
        from distributed import Client, LocalCluster
        n = workers or os.cpu_count() or 1
        # death_timeout: a worker whose scheduler is gone (the service SIGKILLed) ends within seconds instead of
        # waiting for it for good
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=40, death_timeout=DEATH_TIMEOUT)
        return cls(Client(cluster), cluster)

    @classmethod
    def connect(cls, address: str, timeout: float = 10.0) -> Cluster:
        """A client of the scheduler at ``address`` (tcp://host:8786)."""
        from distributed import Client
        return cls(Client(address, timeout=timeout))

    @property
    def address(self) -> str:
        return str(self.client.scheduler.address)

    def workers(self) -> int:
        return len(self.client.scheduler_info().get("workers", {}))

    def warm(self) -> list[int]:
        """Every worker loads (or compiles, once per machine) the compiled code now; returns their pids."""
        return list(self.client.run(_warm).values())

    def run_chunks(self, jobs: list[tuple[BalanceDesign, Chunk]], duration: float, spread: Spread,
                   p: PhysicalParams | None, progress: Callable[[int, int], None] | None = None,
                   cancelled: Callable[[], bool] = lambda: False) -> list[ChunkResult]:
        """Every (design, chunk) on the workers; results in the order given."""
        from distributed import as_completed
        futures = [self.client.submit(_run_chunk_on_one_thread, d, c, duration, spread, p, retries=RETRIES,
                                      pure=False) for d, c in jobs]
        order = {f.key: i for i, f in enumerate(futures)}
        out: list[ChunkResult | None] = [None] * len(futures)
        done = 0
        try:
            for future in as_completed(futures):
                out[order[future.key]] = future.result()
                done += 1
                if progress is not None:
                    progress(done, len(futures))
                if cancelled():
                    raise Cancelled()
        finally:
            if done < len(futures):
                self.client.cancel(futures)
        return [r for r in out if r is not None]

    def estimator(self, runs: int, duration: float, spread: Spread, seed: int, p: PhysicalParams | None,
                  progress: Callable[[int, int], None] | None = None,
                  cancelled: Callable[[], bool] = lambda: False) -> Callable[[list[BalanceDesign]], list[Robustness]]:
        """Estimates of a batch of designs, all their chunks on the workers at once (the tuner's ``evaluate``)."""
        parts = chunks(runs, seed)

        def evaluate(designs: list[BalanceDesign]) -> list[Robustness]:
            jobs = [(d, c) for d in designs for c in parts]
            results = self.run_chunks(jobs, duration, spread, p, progress, cancelled)
            out = []
            for i, d in enumerate(designs):
                mine = results[i * len(parts):(i + 1) * len(parts)]
                out.append(summarize(d, np.concatenate([r[0] for r in mine]), np.concatenate([r[1] for r in mine]),
                                     np.concatenate([r[2] for r in mine]), runs, duration, spread, seed, p))
            return out
        return evaluate

    def runner(self, design: BalanceDesign, duration: float, spread: Spread, p: PhysicalParams | None,
               progress: Callable[[int, int], None] | None = None) -> Callable[[list[Chunk]], list[ChunkResult]]:
        """sim/studies/robustness.py ``estimate``'s ``runner``: its chunks on the workers."""
        return lambda parts: self.run_chunks([(design, c) for c in parts], duration, spread, p, progress)

    def close(self) -> None:
        closer = threading.Thread(target=self._close, daemon=True)
        closer.start()
        closer.join(10.0)

    def _close(self) -> None:
        try:
            self.client.close()
        finally:
            if self._cluster is not None:
                self._cluster.close()

    def __enter__(self) -> Cluster:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SharedCluster:
    """The cluster a service's auto-tune jobs share: ``--dask ADDRESS``'s scheduler, or a LocalCluster of one
    worker process per core, started at the first job (seconds, its workers warmed) and kept until ``close``."""

    def __init__(self, address: str | None) -> None:
        self.address = address
        self._cluster: Cluster | None = None
        self._lock = threading.Lock()

    def __call__(self) -> Cluster:
        with self._lock:
            if self._cluster is None:
                self._cluster = Cluster.connect(self.address) if self.address else Cluster.local()
                self._cluster.warm()
            return self._cluster

    def close(self) -> None:
        with self._lock:
            cluster, self._cluster = self._cluster, None
        if cluster is not None:
            cluster.close()
