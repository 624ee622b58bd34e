"""Progress bars: tqdm, with a lock of this process's threads only.

tqdm's default lock is a multiprocessing semaphore, which forked workers share. A
worker killed while it draws a bar (Ctrl-C, a pool stopped on an error) leaves it
taken for good, and the next bar in the parent then waits for ever."""

from __future__ import annotations

import threading

from tqdm import tqdm

tqdm.set_lock(threading.RLock())

__all__ = ["tqdm"]
