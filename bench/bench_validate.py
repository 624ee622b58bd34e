"""`scan2sim validate` of a 100 000-link SDF, the whole command (start-up included),
ours against an earlier commit in the same run: the two alternate, each run in a
fresh process, and the best of `--repeat` counts (the machine is shared, and its
speed drifts from minute to minute). Also ours with the C scanner off
(SCAN2SIM_NATIVE=0: the element reader alone).

    .venv/bin/python bench/bench_validate.py [--kinds chain dummies tree] [--links 100000]
                                             [--baseline f2b7a97] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO / "bench"))

from bigmodels import KINDS, write_big_sdf  # noqa: E402
from commit_tree import commit_env  # noqa: E402

COMMAND = "from scan2sim.cli import main; import sys; sys.exit(main(['validate', sys.argv[1]]))"


def run(path: Path, env: dict) -> tuple[float, float, float]:
    """Wall s, user + system CPU s and peak RSS (GB) of one validate in a fresh process."""
    t = time.perf_counter()
    # From the model's folder: `python -c` puts the working directory first on the path,
    # and the repository's own scan2sim/ there would shadow the baseline's.
    child = subprocess.Popen([sys.executable, "-c", COMMAND, str(path)], env=env, cwd=path.parent,
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    err = child.stderr.read()
    _, status, usage = os.wait4(child.pid, 0)
    child.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t
    if child.returncode != 0:
        raise SystemExit(f"validate failed: {err.decode().strip()}")
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1e6  # ru_maxrss: KB


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kinds", nargs="+", default=list(KINDS), choices=KINDS)
    ap.add_argument("--links", type=int, default=100_000)
    ap.add_argument("--baseline", default="f2b7a97", help="commit to compare with (default: %(default)s)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        setups = {"ours": dict(os.environ), "ours, no scanner": {**os.environ, "SCAN2SIM_NATIVE": "0"},
                  args.baseline: commit_env(args.baseline, tmp)}
        print(f"| model | {' | '.join(f'{name}: wall, CPU, peak RSS' for name in setups)} | wall ratio "
              f"({args.baseline} / ours) |")
        print("|---|" + "---|" * (len(setups) + 1))
        for kind in args.kinds:
            path = write_big_sdf(tmp / f"{kind}.sdf", args.links, kind)
            for env in setups.values():  # builds the scanner, compiles the baseline's modules
                run(path, env)
            best = {name: (float("inf"), float("inf"), 0.0) for name in setups}
            for _ in range(args.repeat):
                for name, env in setups.items():
                    wall, cpu, rss = run(path, env)
                    best[name] = (min(best[name][0], wall), min(best[name][1], cpu), max(best[name][2], rss))
            cells = " | ".join(f"{w:.2f} s, {c:.2f} s, {m:.2f} GB" for w, c, m in best.values())
            print(f"| {kind} | {cells} | x{best[args.baseline][0] / best['ours'][0]:.2f} |", flush=True)


if __name__ == "__main__":
    main()
