"""Worker processes that end with the process that started them, and Ctrl-C or a
termination signal turned into a clean stop (exit 130 / 143, nothing half-written)."""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor

_PR_SET_PDEATHSIG = 1


class Terminated(KeyboardInterrupt):
    """SIGTERM, delivered like Ctrl-C so that every staged output is cleaned up."""


def die_with_parent() -> None:
    """Ask the kernel to kill this process when its parent dies (Linux). Used as a
    worker initializer and a subprocess preexec_fn: a killed `scan2sim mesh` or
    `sweep` takes its workers with it instead of leaving them running."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            return
        if os.getppid() == 1:  # the parent died before the call took effect
            os._exit(1)


_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


def keep_freed_memory() -> None:
    """Ask glibc's malloc to keep freed memory for reuse (no trimming, large blocks from
    the heap rather than their own mappings), for a process that allocates and frees
    arrays of the same sizes over and over: every block it gives back to the kernel
    costs a page fault per page when it is taken again. A no-op without glibc."""
    try:
        libc = ctypes.CDLL(None)
        libc.mallopt(_M_TRIM_THRESHOLD, 1 << 30)
        libc.mallopt(_M_MMAP_THRESHOLD, 1 << 25)  # glibc's largest
    except (OSError, AttributeError):
        pass


def worker_init() -> None:
    """Initializer for pool workers: die with the parent; Ctrl-C goes to the parent,
    which stops the pool, rather than printing a traceback from every worker."""
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's Terminated: a worker just ends
    signal.setitimer(signal.ITIMER_REAL, 0)
    signal.signal(signal.SIGALRM, signal.SIG_DFL)


# A stop that a library swallowed (trimesh guards many calls with `except BaseException`)
# is raised again every RETRY seconds until the command line takes it (acknowledge).
RETRY = 0.05
_pending: type[BaseException] | None = None


def _stop(kind: type[BaseException]):
    global _pending
    _pending = kind
    signal.setitimer(signal.ITIMER_REAL, RETRY)
    raise kind()


def _on_int(signum, frame):
    _stop(KeyboardInterrupt)


def _on_term(signum, frame):
    _stop(Terminated)


def _again(signum, frame):
    if _pending is None:
        return
    signal.setitimer(signal.ITIMER_REAL, RETRY)
    if isinstance(sys.exc_info()[1], KeyboardInterrupt):
        return  # it is on its way out (cleanup in a finally or __exit__): leave it be
    raise _pending()


def acknowledge() -> None:
    """The stop reached the command line: no more raising it again."""
    global _pending
    _pending = None
    signal.setitimer(signal.ITIMER_REAL, 0)
    # CPython marks the process "ended by Ctrl-C" when a KeyboardInterrupt leaves any
    # exec() or eval() of a string (namedtuple and dataclass builders, library code), and
    # then exits by SIGINT whatever exit code we return. Each exec() of a string clears it.
    exec("pass")  # noqa: S102 - a constant string


def install_handlers() -> None:
    """SIGINT raises KeyboardInterrupt and SIGTERM Terminated (a KeyboardInterrupt) in
    the main thread, again and again until acknowledged, so that neither a library
    that catches everything nor an import that turned SIGINT off can swallow them."""
    acknowledge()
    signal.signal(signal.SIGINT, _on_int)
    signal.signal(signal.SIGTERM, _on_term)
    signal.signal(signal.SIGALRM, _again)


def _terminate(pool) -> None:
    # ProcessPoolExecutor gains terminate_workers() in Python 3.14; before it, its processes.
    if hasattr(pool, "terminate_workers"):
        pool.terminate_workers()
    else:
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            proc.kill()
    # A worker killed while it wrote a big result (a mesh slab) leaves half a message in the
    # result pipe; the pool's manager thread then waits for the rest for ever, and so does
    # exit. This process's own copy of the pipe's write end (never written here) is all
    # that keeps it open: closed, the read ends in EOF and the pool sees its broken workers.
    results = getattr(pool, "_result_queue", None)
    if results is not None:
        results._writer.close()


@contextlib.contextmanager
def worker_pool(workers: int, method: str = "fork") -> Iterator[ProcessPoolExecutor]:
    """A process pool whose workers die with this process and, on Ctrl-C or any
    error, are stopped at once instead of finishing the task they hold."""
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context(method), initializer=worker_init)
    try:
        yield pool
    except BaseException:
        _terminate(pool)
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()


@contextlib.contextmanager
def interrupts_deferred() -> Iterator[None]:
    """Ctrl-C held until the block ends, then raised: some libraries guard their
    optional imports with `except BaseException` (trimesh does), which would swallow
    a KeyboardInterrupt and let the run go on as if nothing was pressed."""
    if threading.current_thread() is not threading.main_thread():
        yield  # signals reach only the main thread (a Dask worker runs tasks in threads)
        return
    hit: list[int] = []
    previous = {s: signal.signal(s, lambda signum, frame: hit.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler if callable(handler) or handler in (signal.SIG_IGN, signal.SIG_DFL)
                          else signal.default_int_handler)
    if hit:
        _stop(Terminated if signal.SIGTERM in hit else KeyboardInterrupt)
