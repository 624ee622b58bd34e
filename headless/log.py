"""The run log (run.h5): one HDF5 file per simulation, every quantity in SI.

Steps are buffered in memory and appended to chunked, resizable datasets every
`flush_every` steps; after the data is on disk the root attribute `n_complete`
is raised and the file flushed again, so a run killed at any moment leaves a
file whose first `n_complete` steps are whole; the reader (scan2sim.exporters.runlog)
keeps those.
Layout: docs/log-format.md."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from scan2sim.errors import UserError
from scan2sim.outputs import file_mark
from scan2sim import __version__
from scan2sim.exporters.runlog import FORMAT, FORMAT_VERSION

CHUNK_STEPS = 512
"""The most steps in one HDF5 chunk. The runner's log process asks for chunks as long as
its flushes, so that each flush writes whole chunks (a flush splitting a chunk costs more)."""
DEFAULT_CHUNK_STEPS = 256

STEP_FIELDS = {
    # name -> shape per step, as a function of (n_dofs, n_links)
    "times": lambda nd, nl: (),
    "joints/position": lambda nd, nl: (nd,),
    "joints/velocity": lambda nd, nl: (nd,),
    "joints/torque": lambda nd, nl: (nd,),
    "links/position": lambda nd, nl: (nl, 3),
    "links/quaternion": lambda nd, nl: (nl, 4),
    "contacts/normal_force": lambda nd, nl: (nl, 3),
    "contacts/friction_force": lambda nd, nl: (nl, 3),
    "contacts/point": lambda nd, nl: (nl, 3),
    "com": lambda nd, nl: (3,),
}
BALL_FIELDS = {"ball/rotation": (3,), "ball/angular_velocity": (3,)}


@dataclass
class Header:
    engine: str
    timestep: float
    model: str
    dof_names: list[str]
    link_names: list[str]
    controller: dict
    scene: dict
    physics: dict
    model_file: str = ""
    total_mass: float = 0.0
    ball: dict | None = None
    """radius, mass, position (SI) when the scene has a treadmill ball."""
    controller_state: dict[str, int] = field(default_factory=dict)
    """Controller state name -> width of its per-step vector."""


STATE_GROUPS = ("muscles/",)
"""Groups of the log a controller's states may name themselves (the Hill muscles')."""


def state_dataset(name: str) -> str:
    """Where a controller state goes in the log: `controller/<name>`, or `muscles/<field>`
    for a state named so; any other name with a '/' is refused (it could overwrite the
    log's own datasets)."""
    if "/" not in name:
        return f"controller/{name}"
    if name.startswith(STATE_GROUPS) and "/" not in name[name.index("/") + 1:]:
        return name
    raise UserError(f"controller state {name!r}: a state is named without '/' (or muscles/<field>); rename it")


def one_step(obs, controller_state: dict | None = None):
    """One observation and its controller state as a block of one step (append_steps' arguments)."""
    from .engines.base import Steps
    return Steps.stack([obs]), {k: np.asarray(v)[None] for k, v in (controller_state or {}).items()}


class LogWriter:
    """Append steps with `append(obs, controller_state)`; `close(status, message)`."""

    def __init__(self, path: str | Path, header: Header, flush_every: int = 100, chunk_steps: int | None = None):
        self.path = Path(path)
        self.header = header
        self.flush_every = max(1, int(flush_every))
        self.chunk_steps = min(CHUNK_STEPS, max(1, int(chunk_steps))) if chunk_steps else DEFAULT_CHUNK_STEPS
        self.n_complete = 0
        nd, nl = len(header.dof_names), len(header.link_names)
        self._shapes = {k: f(nd, nl) for k, f in STEP_FIELDS.items()}
        if header.ball is not None:
            self._shapes.update(BALL_FIELDS)
        self._states = {k: (state_dataset(k), w) for k, w in header.controller_state.items()}
        """Controller state name -> (its dataset, its width)."""
        for dataset, w in self._states.values():
            self._shapes[dataset] = (w,)
        self._buffer: dict[str, list] = {k: [] for k in self._shapes}
        self._pending = 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # A chunk cache that holds a whole chunk of every dataset: a flush then writes each
        # chunk once instead of reading back and rewriting the ones larger than the 1 MB default.
        self._file = h5py.File(self.path, "w", rdcc_nbytes=8 * 1024 ** 2, rdcc_w0=1.0)
        self._create()

    def _create(self):
        f, h = self._file, self.header
        a = f.attrs
        a["format"] = FORMAT
        a["format_version"] = FORMAT_VERSION
        # Fixed-length, so it sits in the file's first bytes where --force looks for it (scan2sim.outputs).
        a["written_by"] = np.bytes_(file_mark("run-log"))
        a["scan2sim_version"] = __version__
        a["engine"] = h.engine
        a["timestep"] = float(h.timestep)
        a["units"] = "SI"
        a["model"] = h.model
        a["model_file"] = h.model_file
        a["total_mass"] = float(h.total_mass)
        a["controller"] = json.dumps(h.controller, sort_keys=True)
        a["scene"] = json.dumps(h.scene, sort_keys=True)
        a["physics"] = json.dumps(h.physics, sort_keys=True)
        a["status"] = "running"
        a["message"] = ""
        a["n_complete"] = 0
        text = h5py.string_dtype()
        f.create_dataset("joints/names", data=np.array(h.dof_names, dtype=object), dtype=text)
        f.create_dataset("links/names", data=np.array(h.link_names, dtype=object), dtype=text)
        if h.ball is not None:
            g = f.require_group("ball")
            for k, v in h.ball.items():
                if v is not None:
                    g.attrs[k] = json.dumps(v, sort_keys=True) if isinstance(v, dict) else v
        # Dataset handles kept: a lookup by name is slow next to a write, and a flush does a dozen.
        self._datasets = {k: f.create_dataset(k, shape=(0, *shape), maxshape=(None, *shape), dtype="f8",
                                              chunks=(self.chunk_steps, *shape), fillvalue=np.nan)
                          for k, shape in self._shapes.items()}
        f["times"].attrs["unit"] = "s"
        for k, unit in (("joints/position", "rad or m"), ("joints/velocity", "rad/s or m/s"),
                        ("joints/torque", "N m or N"), ("links/position", "m"), ("contacts/normal_force", "N"),
                        ("contacts/friction_force", "N"), ("contacts/point", "m"), ("com", "m")):
            f[k].attrs["unit"] = unit
        f.flush()

    def append(self, obs, controller_state: dict | None = None):
        """Append one step (an engines.base.Observation)."""
        self.append_steps(*one_step(obs, controller_state))

    def append_steps(self, steps, controller_state: dict | None = None):
        """Append a block of steps (engines.base.Steps) with the controller state per step."""
        b, n = self._buffer, len(steps)
        for key, value in (("times", steps.time), ("joints/position", steps.q), ("joints/velocity", steps.qd),
                           ("joints/torque", steps.tau), ("links/position", steps.link_pos),
                           ("links/quaternion", steps.link_quat), ("contacts/normal_force", steps.contact_normal),
                           ("contacts/friction_force", steps.contact_friction), ("contacts/point", steps.contact_point),
                           ("com", steps.com)):
            b[key].append(value)
        if "ball/rotation" in b:
            b["ball/rotation"].append(steps.ball_rotation)
            b["ball/angular_velocity"].append(steps.ball_angular_velocity)
        for k, (dataset, width) in self._states.items():
            rows = (controller_state or {}).get(k)
            b[dataset].append(rows if rows is not None else np.full((n, width), np.nan))
        self._pending += n
        if self._pending >= self.flush_every:
            self.flush()

    @property
    def pending(self) -> int:
        """Steps appended since the last flush."""
        return self._pending

    def flush(self, whole_chunks: bool = False):
        """Write the buffered steps; with `whole_chunks`, only as many as fill whole HDF5
        chunks (the rest stay buffered): a flush that ends inside a chunk writes that
        whole chunk, and writes it again with the next."""
        n_new = self._pending
        if whole_chunks:
            n_new = (self.n_complete + n_new) // self.chunk_steps * self.chunk_steps - self.n_complete
        if n_new <= 0 or self._file is None:
            return
        f = self._file
        n = self.n_complete
        for k, blocks in self._buffer.items():
            d = self._datasets[k]
            d.resize(n + n_new, axis=0)
            shape = (-1, *self._shapes[k])
            data = (np.asarray(blocks[0], dtype=float).reshape(shape) if len(blocks) == 1 else
                    np.concatenate([np.asarray(x, dtype=float).reshape(shape) for x in blocks]))
            d.write_direct(np.ascontiguousarray(data[:n_new]), dest_sel=np.s_[n:n + n_new])
            blocks.clear()
            if n_new < len(data):
                blocks.append(data[n_new:])
        self._pending -= n_new
        # Data first, then the count: a kill between the two only loses the newest block.
        f.flush()
        self.n_complete = n + n_new
        f.attrs["n_complete"] = self.n_complete
        f.flush()

    def note(self, key: str, value):
        """An extra root attribute (e.g. an engine's diagnostic count)."""
        if self._file is not None:
            self._file.attrs[key] = value

    def close(self, status: str = "finished", message: str = ""):
        if self._file is None:
            return
        self.flush()
        self._file.attrs["status"] = status
        self._file.attrs["message"] = message
        self._file.close()
        self._file = None

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            self.close("error", str(exc))
        else:
            self.close()
