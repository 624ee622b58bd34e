"""Progress bars survive a worker killed while it draws one."""

from __future__ import annotations

import io
import os
import threading


def test_a_worker_killed_while_drawing_a_bar_leaves_the_parent_able_to_draw():
    """tqdm's default lock is a semaphore forked workers share: a worker that dies holding
    it (killed mid-bar by Ctrl-C or a stopped pool) left every later bar in the parent
    waiting for ever (a fresh-clone CI run hung so in the mesh tests)."""
    from scan2sim.progress import tqdm
    tqdm.get_lock()  # the parent has drawn a bar before it forks its workers
    pid = os.fork()
    if pid == 0:
        tqdm.get_lock().acquire()
        os._exit(0)  # dies holding the lock
    os.waitpid(pid, 0)
    drawn = threading.Event()

    def draw():
        with tqdm(total=2, file=io.StringIO()) as bar:
            bar.update(2)
        drawn.set()

    threading.Thread(target=draw, daemon=True).start()
    assert drawn.wait(10), "a progress bar waits for a lock a dead worker took"
