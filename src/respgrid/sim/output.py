"""Writing a simulated run to a folder: readings, truth, picture and a summary of causes.

``write_run(run, "run/")`` writes

- ``readings.csv``: the readings format ``respgrid build`` reads (map frame, odometry poses,
  ``t,x,y,theta,range,sensor,cause``; ``range = inf`` for no echo);
- ``truth.npz``: :class:`respgrid.sim.truth.Truth` (true poses, occupied, seen and
  specular-hard cells, specular-hard surfaces);
- ``truth.png``: echo points by cause beside the truth grid (needs matplotlib);
- ``summary.json``: counts and fractions of each cause, and the run's parameters.

Every file is written atomically and none is overwritten unless asked; the same run gives
the same bytes.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

from respgrid.core.atomic import atomic_write_text, check_writable
from respgrid.core.grid import GridSpec
from respgrid.errors import ConfigError
from respgrid.io.readings import write_readings_csv
from respgrid.sim.kernel import CAUSES
from respgrid.sim.simulate import SimRun
from respgrid.sim.truth import Truth, check_truth_memory, default_spec

__all__ = ["RUN_FILES", "cause_summary", "format_summary", "write_run"]

RUN_FILES = ("readings.csv", "truth.npz", "truth.png", "summary.json")


def cause_summary(run: SimRun) -> dict[str, object]:
    """Counts and fractions per cause, and what produced the run (JSON-ready)."""
    counts = run.cause_counts()
    n = max(1, len(run))
    echo = {k: (v.value if hasattr(v, "value") else v) for k, v in asdict(run.echo).items()}
    return {
        "world": run.world.name,
        "rig": run.rig.name,
        "readings": len(run),
        "causes": counts,
        "fractions": {c: round(counts[c] / n, 4) for c in CAUSES},
        "echo_model": echo,
    }


def format_summary(run: SimRun) -> str:
    """A small table of causes for the terminal."""
    counts = run.cause_counts()
    n = max(1, len(run))
    lines = [f"{len(run)} readings in {run.world.name} with rig {run.rig.name}:"]
    lines += [f"  {c:<9} {counts[c]:>8}  {100.0 * counts[c] / n:5.1f} %" for c in CAUSES]
    return "\n".join(lines)


def check_run_outputs(
    out_dir: str | Path, spec: GridSpec, *, picture: bool = True, overwrite: bool = False
) -> None:
    """Refuse, before simulating, outputs that could not be written or a truth too large.

    Raises
    ------
    OutputExistsError
        An output exists and ``overwrite`` is false.
    ConfigError
        ``out_dir`` is a file or cannot be written into; the truth grid does not fit.
    """
    folder = Path(out_dir)
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"--out {folder} is a file; simulate writes into a folder")
    for name in RUN_FILES:
        if picture or name != "truth.png":
            check_writable(folder / name, overwrite=overwrite)
    check_truth_memory(spec)


def write_run(
    run: SimRun,
    out_dir: str | Path,
    *,
    spec: GridSpec | None = None,
    picture: bool = True,
    overwrite: bool = False,
) -> Truth:
    """Write ``run`` into ``out_dir`` (see the module docstring); returns the truth written.

    ``spec`` is the truth's grid (default: the world's bounds at 4 cm). ``picture=False``
    skips ``truth.png`` (and matplotlib).
    """
    folder = Path(out_dir)
    names = [n for n in RUN_FILES if picture or n != "truth.png"]
    for name in names:
        check_writable(folder / name, overwrite=overwrite)
    truth = run.truth(spec if spec is not None else default_spec(run.world))
    write_readings_csv(folder / "readings.csv", run.readings, overwrite=overwrite)
    truth.save(folder / "truth.npz", overwrite=overwrite)
    if picture:
        from respgrid.viz.worlds import save_truth_png

        save_truth_png(run, truth, folder / "truth.png", overwrite=overwrite)
    text = json.dumps(cause_summary(run), indent=2, sort_keys=True) + "\n"
    atomic_write_text(folder / "summary.json", text, overwrite=overwrite)
    return truth
