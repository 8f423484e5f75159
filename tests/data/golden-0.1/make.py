"""Write the golden state files of respgrid 0.1 (run once, against the 0.1 code only).

    cd <checkout of 0.1, commit f9319df> && PYTHONPATH=src python tests/data/golden-0.1/make.py

It writes, beside this script: ``readings.csv`` (the readings, every float written with
``repr`` so that reading it back is exact), one state file per case of :data:`CASES` and
``sha256.json`` (per file, per array: SHA-256 over dtype, shape and bytes, as read from the
file with ``numpy.load``). ``tests/test_golden_state.py`` loads the files with the current
code and checks them against a rebuild from ``readings.csv`` and against ``sha256.json``.
Rerunning it on later code would overwrite the golden files with that code's output, which
defeats them: it refuses to run unless the package version is 0.1.x.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
from respgrid.checkpoint import save_checkpoint

import respgrid
from respgrid import GridSpec, ResponseGrid, SonarModel, TiledGrid

HERE = Path(__file__).resolve().parent
SEED = 20261216
COUNT = 300
SPEC = GridSpec(resolution=0.1, shape=(15, 20), origin=(0.0, 0.0))  # 15 rows x 20 cols
SONAR = SonarModel(beam_width=math.radians(25.0), max_range=1.6, min_range=0.1)
DIRECTIONS = 8
HALF_LIFE = 6.0
CHECKPOINT_DONE = 170
TILED_RESOLUTION = 0.2  # coarse: the cones reach 1.6 m past the readings' box

# name -> (method, coverage, hits, half_life); every case is a fixed grid built with
# update_many over all readings, except the tiled grid and the checkpoint (first 170).
CASES: dict[str, tuple[str, bool, bool, float | None]] = {
    "bayes": ("bayes", True, True, None),
    "dempster-shafer": ("dempster-shafer", True, True, None),
    "winner-take-all": ("winner-take-all", True, True, None),
    "dempster-shafer-bare": ("dempster-shafer", False, False, None),
    "bayes-half-life": ("bayes", True, True, HALF_LIFE),
    "tiled-dempster-shafer": ("dempster-shafer", True, True, None),
    "checkpoint-winner-take-all": ("winner-take-all", True, True, None),
}


def make_readings() -> dict[str, np.ndarray]:
    """300 readings inside the 2 m x 1.5 m grid; every 11th one is a no-echo (inf)."""
    rng = np.random.default_rng(SEED)
    r = rng.uniform(0.15, 1.5, COUNT)
    r[::11] = math.inf
    return {
        "t": np.round(np.arange(COUNT) * 0.05, 2),
        "x": rng.uniform(0.2, 1.8, COUNT),
        "y": rng.uniform(0.2, 1.3, COUNT),
        "theta": rng.uniform(-math.pi, math.pi, COUNT),
        "range": r,
    }


def write_csv(path: Path, readings: dict[str, np.ndarray]) -> None:
    names = ("t", "x", "y", "theta", "range")
    lines = [",".join(names)]
    for i in range(COUNT):
        lines.append(",".join(repr(float(readings[k][i])) for k in names))
    path.write_text("\n".join(lines) + "\n", encoding="ascii")


def digest(a: np.ndarray) -> str:
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str}|{a.shape}|".encode())
    h.update(a.tobytes())
    return h.hexdigest()


def main() -> int:
    if not respgrid.__version__.startswith("0.1"):
        print(f"refusing: respgrid {respgrid.__version__} is not 0.1", file=sys.stderr)
        return 1
    path = HERE / "readings.csv"
    write_csv(path, make_readings())
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    t, x, y, theta, r = data.T
    sums: dict[str, Any] = {"respgrid_version": respgrid.__version__}
    for name, (method, coverage, hits, half_life) in CASES.items():
        out = HERE / f"{name}.npz"
        out.unlink(missing_ok=True)
        options = {"coverage": coverage, "hits": hits, "half_life": half_life}
        if name.startswith("tiled"):
            tiled = TiledGrid(TILED_RESOLUTION, SONAR, method, DIRECTIONS, tile_cells=8, **options)
            tiled.update_many(x, y, theta, r, t=t)
            tiled.save(out)
        elif name.startswith("checkpoint"):
            grid = ResponseGrid(SPEC, SONAR, method, DIRECTIONS, **options)
            k = CHECKPOINT_DONE
            grid.update_many(x[:k], y[:k], theta[:k], r[:k], t=t[:k])
            save_checkpoint(out, grid, done=k, fingerprint="golden-0.1")
        else:
            grid = ResponseGrid(SPEC, SONAR, method, DIRECTIONS, **options)
            grid.update_many(x, y, theta, r, t=t)
            grid.save(out)
        with np.load(out) as archive:
            sums[name] = {k: digest(archive[k]) for k in sorted(archive.files)}
        print(f"{out.name}: {out.stat().st_size} bytes, arrays {sorted(sums[name])}")
    (HERE / "sha256.json").write_text(json.dumps(sums, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
