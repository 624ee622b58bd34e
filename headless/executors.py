"""One interface for fanning work out: local processes (default) or a Dask
distributed cluster ('dask://host:port'). `run_all(fn, items)` yields
(index, result) as each finishes."""

from __future__ import annotations

import concurrent.futures as cf
import importlib
import multiprocessing
from typing import Callable, Iterator

from scan2sim.errors import UserError
from scan2sim.processes import worker_init


class LocalExecutor:
    """Worker processes on this machine. On Linux they are forked from this process once
    `preload`'s modules are imported here, before any thread starts (the pool launches
    them at once): a spawned worker re-imports the simulators, which a one-process
    sweep pays once and a two-process sweep pays on top of its runs (docs/performance.md)."""

    def __init__(self, workers: int | None = None, preload: tuple[str, ...] = ()):
        self.workers = workers or max(1, multiprocessing.cpu_count())
        self.describe = f"local processes ({self.workers})"
        self._pool = None
        if self.workers > 1:
            method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
            if method == "fork":
                for name in preload:
                    importlib.import_module(name)
            self._pool = cf.ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context(method),
                                                initializer=worker_init)
            self._pool.submit(int).result()  # launch the workers now, while this process has one thread

    def run_all(self, fn: Callable, items: list) -> Iterator[tuple[int, object]]:
        if self._pool is None:
            for k, item in enumerate(items):
                yield k, fn(item)
            return
        futures = {self._pool.submit(fn, item): k for k, item in enumerate(items)}
        for f in cf.as_completed(futures):
            yield futures[f], f.result()

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None


class DaskExecutor:
    def __init__(self, address: str):
        try:
            from dask.distributed import Client
        except ImportError:
            raise UserError("--executor dask:// needs dask.distributed: pip install 'dask[distributed]'") from None
        try:
            self.client = Client(address, timeout=10)
        except (OSError, TimeoutError) as e:
            raise UserError(f"cannot reach the Dask scheduler at {address} ({e}); start it with 'dask scheduler' "
                            "and workers with 'dask worker ADDRESS'") from None
        self.describe = f"Dask cluster at {address}"

    def run_all(self, fn: Callable, items: list) -> Iterator[tuple[int, object]]:
        from dask.distributed import as_completed
        futures = [self.client.submit(fn, item, pure=False) for item in items]
        index = {f.key: k for k, f in enumerate(futures)}
        for f in as_completed(futures):
            yield index[f.key], f.result()

    def close(self):
        self.client.close()


def make_executor(spec: str | None, workers: int | None = None, preload: tuple[str, ...] = ()):
    if not spec or spec == "local":
        return LocalExecutor(workers, preload)
    if spec.startswith("dask://"):
        return DaskExecutor("tcp://" + spec[len("dask://"):])
    if spec.startswith("tcp://"):
        return DaskExecutor(spec)
    raise UserError(f"unknown executor {spec!r}; use 'local' or 'dask://HOST:PORT'")
