"""Issue 14's figure on the README demo's synthetic insect (flat ground, 0.5 s
evaluations, population 16, 10 generations, seeded, 2 local workers): the front's
hypervolume never falls and ends above generation 0's, the search finds a network at
least twice as fast as the fitted tripod it starts from and no less stable, and that
network's replay is the evaluation and renders."""

import csv
import json

import numpy as np
import pytest

from scan2sim.cli import main
from scan2sim.exporters.runlog import read_log
from scan2sim.headless.objectives import scores

pytestmark = pytest.mark.slow


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def run(insect, tmp_path_factory):
    out = tmp_path_factory.mktemp("optimize") / "opt"
    assert main(["optimize", str(insect / "model.xml"), "--population", "16", "--generations", "10", "--duration",
                 "0.5", "--workers", "2", "--seed", "1", "--out", str(out), "--no-progress"]) == 0
    return out


def test_hypervolume_grows_and_a_solution_dominates_the_tripod_at_twice_its_speed(run):
    hv = [float(h["hypervolume"]) for h in _rows(run / "history.csv")]
    assert len(hv) == 11 and all(b >= a for a, b in zip(hv, hv[1:])) and hv[-1] > hv[0], hv
    tripod = _rows(run / "evaluations.csv")[0]
    assert tripod["generation"] == "0" and tripod["index"] == "0" and tripod["status"] == "finished"
    speed, stability = float(tripod["speed_m_s"]), float(tripod["stability_m"])
    assert speed > 0
    better = json.loads((run / "summary.json").read_text())["chosen"]["fastest_as_stable"]
    assert better["speed_m_s"] >= 2 * speed and better["stability_m"] >= stability, (better, speed, stability)
    # It is the fastest such row of the front.
    front = _rows(run / "pareto.csv")
    as_stable = [float(r["speed_m_s"]) for r in front if float(r["stability_m"]) >= stability]
    assert better["speed_m_s"] == max(as_stable)


def test_the_better_network_replays_as_evaluated_and_renders(run, insect, tmp_path):
    better = json.loads((run / "summary.json").read_text())["chosen"]["fastest_as_stable"]
    log = tmp_path / "better.h5"
    assert main(["simulate", str(insect / "model.xml"), "--oscillators", str(run / better["solution"]),
                 "--scene", "flat", "--duration", "0.5", "--out", str(log), "--no-progress"]) == 0
    assert scores(read_log(log), {}).speed == better["speed_m_s"]
    frames = tmp_path / "frames"
    assert main(["render", str(log), "--model", str(insect / "model.xml"), "--out", str(frames), "--frames", "1:3",
                 "--resolution", "320x180", "--no-video"]) == 0
    from PIL import Image
    pictures = sorted(frames.glob("*.png"))
    assert len(pictures) == 3
    pixels = np.asarray(Image.open(pictures[-1]).convert("L"), dtype=float)
    assert pixels.std() > 5  # something is drawn, not an empty frame
