"""Another commit of this repository importable as `scan2sim`, for benchmarks that time
our own code against an earlier version of it in the same run."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def commit_env(commit: str, tmp: Path) -> dict:
    """Environment for a child interpreter that imports `commit`'s tree (from `git archive`,
    laid out as the package) instead of the working tree, with its own native-code cache."""
    tree, root = tmp / f"tree-{commit}", tmp / f"root-{commit}"
    if not tree.exists():
        tree.mkdir()
        archive = subprocess.run(["git", "-C", str(REPO), "archive", commit], check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
        (root / "scan2sim").mkdir(parents=True)
        for f in (tree / "scan2sim").iterdir():
            (root / "scan2sim" / f.name).symlink_to(f)
        for sub in ("exporters", "mesh_pipeline", "headless", "blender_addon"):
            (root / "scan2sim" / sub).symlink_to(tree / sub)
    return {**os.environ, "PYTHONPATH": str(root), "SCAN2SIM_CACHE": str(tmp / f"cache-{commit}")}
