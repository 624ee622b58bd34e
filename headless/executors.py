"""One interface for fanning work out: local processes (default) or a Dask
distributed cluster ('dask://host:port'). `run_all(fn, items)` yields
(index, result) as each finishes."""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
from typing import Callable, Iterator

from scan2sim.errors import UserError


class LocalExecutor:
    def __init__(self, workers: int | None = None):
        self.workers = workers or max(1, multiprocessing.cpu_count())
        self.describe = f"local processes ({self.workers})"

    def run_all(self, fn: Callable, items: list) -> Iterator[tuple[int, object]]:
        if self.workers == 1:
            for k, item in enumerate(items):
                yield k, fn(item)
            return
        ctx = multiprocessing.get_context("spawn")
        with cf.ProcessPoolExecutor(self.workers, mp_context=ctx) as pool:
            futures = {pool.submit(fn, item): k for k, item in enumerate(items)}
            for f in cf.as_completed(futures):
                yield futures[f], f.result()

    def close(self):
        pass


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


def make_executor(spec: str | None, workers: int | None = None):
    if not spec or spec == "local":
        return LocalExecutor(workers)
    if spec.startswith("dask://"):
        return DaskExecutor("tcp://" + spec[len("dask://"):])
    if spec.startswith("tcp://"):
        return DaskExecutor(spec)
    raise UserError(f"unknown executor {spec!r}; use 'local' or 'dask://HOST:PORT'")
