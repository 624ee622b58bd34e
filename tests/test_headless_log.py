"""The HDF5 run log: layout, SI attributes, flushing, truncation to complete steps."""

import h5py
import numpy as np
import pytest

from scan2sim.errors import UserError
from scan2sim.headless.engines.base import Observation
from scan2sim.exporters.runlog import read_log
from scan2sim.headless.log import Header, LogWriter


def _obs(t, nd=3, nl=2):
    k = t * 1000
    return Observation(t, np.full(nd, k), np.full(nd, -k), np.full(nd, 2 * k), np.full((nl, 3), k),
                       np.tile([1.0, 0, 0, 0], (nl, 1)), np.zeros((nl, 3)), np.zeros((nl, 3)),
                       np.full((nl, 3), np.nan), np.array([k, 0, 0]), np.array([k, 0, 0]), np.zeros(3))


def _header(**kw):
    return Header("pybullet", 1e-3, "m", ["a", "b", "c"], ["L0", "L1"], {"kind": "x"}, {"kind": "flat"},
                  {"timestep": 1e-3}, ball={"radius": 0.005, "mass": 5e-5}, controller_state={"s": 2}, **kw)


def test_layout_and_roundtrip(tmp_path):
    path = tmp_path / "run.h5"
    with LogWriter(path, _header(), flush_every=4) as w:
        for k in range(10):
            w.append(_obs(k * 1e-3), {"s": np.array([k, -k])})
    log = read_log(path)
    assert log.n_steps == 10 and log.attrs["status"] == "finished" and log.attrs["units"] == "SI"
    assert log.attrs["engine"] == "pybullet" and log.attrs["scene"] == {"kind": "flat"}
    assert log.dof_names == ["a", "b", "c"] and log.link_names == ["L0", "L1"]
    np.testing.assert_allclose(log.joint("b", "velocity"), -np.arange(10))
    assert log.data["links/quaternion"].shape == (10, 2, 4)
    np.testing.assert_allclose(log.data["controller/s"][:, 1], -np.arange(10))
    assert log.attrs["ball"]["radius"] == 0.005
    with h5py.File(path) as f:  # plain h5py can read it
        assert f["times"].chunks is not None and f["joints/position"].maxshape[0] is None


def test_unflushed_steps_are_not_read(tmp_path):
    path = tmp_path / "run.h5"
    w = LogWriter(path, _header(), flush_every=4)
    for k in range(10):
        w.append(_obs(k * 1e-3))
    # Simulate a crash: the datasets are longer than the count of complete steps.
    w._file.flush()
    with h5py.File(path, "r") as f:
        assert f.attrs["n_complete"] == 8
    w._file.close()
    log = read_log(path)
    assert log.n_steps == 8 and log.attrs["status"] == "running"


def test_whole_chunk_flushes_keep_the_rest_buffered(tmp_path):
    path = tmp_path / "run.h5"
    w = LogWriter(path, _header(), flush_every=10 ** 6, chunk_steps=4)
    for k in range(7):
        w.append(_obs(k * 1e-3), {"s": np.array([k, -k])})
    w.flush(whole_chunks=True)
    assert (w.n_complete, w.pending) == (4, 3)
    for k in range(7, 10):
        w.append(_obs(k * 1e-3), {"s": np.array([k, -k])})
    w.flush(whole_chunks=True)
    assert (w.n_complete, w.pending) == (8, 2)
    w.close()
    log = read_log(path)
    assert log.n_steps == 10
    np.testing.assert_allclose(log.data["times"], np.arange(10) * 1e-3)
    np.testing.assert_allclose(log.data["controller/s"][:, 1], -np.arange(10))
    np.testing.assert_allclose(log.data["links/position"][:, 1, 0], np.arange(10))


def test_not_a_log(tmp_path):
    p = tmp_path / "x.h5"
    with h5py.File(p, "w") as f:
        f["a"] = 1
    with pytest.raises(UserError, match="not a scan2sim run log"):
        read_log(p)
    (tmp_path / "bad.h5").write_text("nope")
    with pytest.raises(UserError, match="not a readable HDF5"):
        read_log(tmp_path / "bad.h5")
