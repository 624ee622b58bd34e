"""The run log written by a child process, so that decoding and HDF5 writing
(docs/performance.md) run beside the simulation instead of in it.

The child is forked after the engine is built, so it holds a copy of the engine: the
parent can hand it an engine's raw per-step arrays (in shared memory slots, no copy)
and the child turns them into observations (`engine.decode`) and writes them. Decoded
blocks (PyBullet, closed-loop controllers) travel through the pipe instead. The child
dies with the parent (PR_SET_PDEATHSIG), so a killed run leaves what a killed
single-process run leaves: the log up to its last flush."""

from __future__ import annotations

import gc
import mmap
import os
import sys
import threading
import traceback
from multiprocessing import Pipe

import numpy as np

from scan2sim.errors import UserError
from scan2sim.processes import interrupts_deferred, keep_freed_memory, worker_init

from .log import Header, LogWriter, one_step

SLOTS = 2
MAX_UNFLUSHED = 4
CHUNK = 128
"""Steps per HDF5 chunk of the child's log (at most the flush interval)."""


def open_log(path, header: Header, flush_every: int, engine=None, block: int = 0, beside: bool = True):
    """The run's log writer: a LogProcess (beside the run) or an InlineLog (in its process)."""
    if beside:
        return LogProcess(path, header, flush_every, engine=engine, block=block)
    return InlineLog(path, header, flush_every, engine=engine)


class InlineLog(LogWriter):
    """LogProcess's interface, written in the run's own process: for runs that already
    fill every core (an optimisation's evaluations), where a writer process per run
    only competes with the other runs."""

    def __init__(self, path, header: Header, flush_every: int, engine=None):
        super().__init__(path, header, flush_every=1, chunk_steps=flush_every)
        self.engine = engine

    def slot(self) -> None:
        """No shared slots: the engine decodes its steps in this process."""
        return None

    def close(self, status: str = "finished", message: str = ""):
        overflow = self.engine.contact_overflow if self.engine is not None else 0
        if overflow and self._file is not None:
            self.note("contact_overflow_steps", overflow)
        super().close(status, message)


def _shared(shape: tuple, dtype=np.float64) -> np.ndarray:
    size = max(1, int(np.prod(shape)) * np.dtype(dtype).itemsize)
    out = np.frombuffer(mmap.mmap(-1, size), dtype=dtype, count=int(np.prod(shape))).reshape(shape)
    out.fill(0)  # touch every page now, not inside the step loop
    return out


class LogProcess:
    """LogWriter's interface (append, append_steps, close) plus raw slots for an engine
    that can decode its own arrays (`slot()`, `submit_raw`)."""

    def __init__(self, path, header: Header, flush_every: int, engine=None, block: int = 0):
        self.flush_every = flush_every
        self.engine = engine
        layout = engine.raw_layout() if engine is not None and engine.records_raw and block else None
        self.slots = [{k: _shared((block, *shape), dtype) for k, (shape, dtype) in layout.items()}
                      for _ in range(SLOTS)] \
            if layout else []
        self._free = list(range(len(self.slots)))
        self._conn, child = Pipe()
        sys.stdout.flush()
        sys.stderr.flush()
        if engine is not None:
            engine.fork_advice(keep_out=True)
        try:
            pid = os.fork()
            if pid == 0:
                self._conn.close()
                _child(child, path, header, flush_every, engine, self.slots)
        finally:
            if engine is not None:
                engine.fork_advice(keep_out=False)
        child.close()
        self.pid = pid
        self._expect("ready")

    # -- parent side ---------------------------------------------------------------------------------
    def _expect(self, what: str):
        try:
            kind, payload = self._recv()
        except EOFError:
            self._reap()
            raise UserError("the log writer process died; the log may be incomplete") from None
        if kind == "error":
            self._reap()
            raise UserError(payload)
        if kind != what:
            raise RuntimeError(f"log writer said {kind!r}, expected {what!r}")
        return payload

    # A message is written (and read) in several pieces; Ctrl-C between two would leave half
    # a message in the pipe and both sides waiting for the rest. It is held to the end.
    def _send(self, message) -> None:
        with interrupts_deferred():
            self._conn.send(message)

    def _recv(self):
        with interrupts_deferred():
            return self._conn.recv()

    def _reap(self):
        if self.pid:
            os.waitpid(self.pid, 0)
            self.pid = 0

    def slot(self) -> tuple[int, dict] | None:
        """A free shared slot (index, arrays); waits for the child to finish one if both are busy."""
        if not self.slots:
            return None
        while not self._free:
            self._free.append(self._expect("free"))
        k = self._free.pop()
        return k, self.slots[k]

    def submit_raw(self, k: int, n: int, small: dict, state: dict):
        """Hand slot k's first n steps to the child; `small` are the raw entries not in the slot."""
        if n == 0:
            self._free.append(k)
            return
        self._send(("raw", (k, n, small, state)))

    def append(self, obs, controller_state=None):
        self.append_steps(*one_step(obs, controller_state))

    def append_steps(self, steps, controller_state=None):
        self._send(("steps", (steps, controller_state)))

    def note(self, key: str, value):
        """An extra root attribute of the log."""
        self._send(("note", (key, value)))

    def close(self, status: str = "finished", message: str = ""):
        if not self.pid:
            return
        # Steps the parent decoded itself (closed-loop controllers) were counted there.
        self._send(("close", (status, message, self.engine.contact_overflow if self.engine is not None else 0)))
        try:
            while True:
                kind, payload = self._recv()
                if kind == "closed":
                    break
                if kind == "error":
                    raise UserError(payload)
        except EOFError:
            raise UserError("the log writer process died before closing the log; it may be incomplete") from None
        finally:
            self._conn.close()
            # The log is complete once the child says so; its exit (tearing down a copy
            # of the simulator's address space) takes tens of milliseconds: reap it aside.
            pid, self.pid = self.pid, 0
            threading.Thread(target=os.waitpid, args=(pid, 0), daemon=True).start()


def _child(conn, path, header, flush_every, engine, slots):
    # The collector leaves the objects inherited from the parent alone: walking them would
    # write to (and so copy) every page they sit on.
    gc.freeze()
    worker_init()
    keep_freed_memory()  # each block decodes into, and flushes from, arrays of the same sizes
    code = 0
    try:
        try:
            # Blocks are flushed by the loop below, not by the writer.
            writer = LogWriter(path, header, flush_every=sys.maxsize, chunk_steps=min(flush_every, CHUNK))
        except Exception as e:
            conn.send(("error", f"cannot create the log {path} ({e}); check the folder exists and is writable"))
            return
        conn.send(("ready", None))
        while True:
            try:
                kind, payload = conn.recv()
            except EOFError:
                return
            if kind == "steps":
                writer.append_steps(*payload)
            elif kind == "note":
                writer.note(*payload)
            elif kind == "raw":
                k, n, small, state = payload
                raw = {key: a[:n] for key, a in slots[k].items()}
                raw.update(small)
                writer.append_steps(engine.decode(raw), state)  # decode copies out of the slot
                conn.send(("free", k))
            if kind in ("steps", "raw") and (not conn.poll() or writer.pending >= MAX_UNFLUSHED * flush_every):
                # Whole chunks only, once nothing waits: the end of a run sends short blocks
                # faster than a flush's fixed cost, and a flush ending inside a chunk
                # writes it whole, again at the next. A kill loses the unflushed steps, as
                # it would have a moment earlier; a writer that cannot keep up still
                # flushes every MAX_UNFLUSHED blocks.
                writer.flush(whole_chunks=True)
            if kind == "close":
                status, message, parent_overflow = payload
                overflow = (engine.contact_overflow if engine is not None else 0) + parent_overflow
                if overflow:
                    writer.note("contact_overflow_steps", overflow)
                writer.close(status, message)
                conn.send(("closed", None))
                return
    except Exception as e:
        code = 1
        try:
            conn.send(("error", f"writing the log {path} failed ({type(e).__name__}: {e})"))
        except OSError:
            pass
        traceback.print_exc()
    finally:
        conn.close()
        os._exit(code)
