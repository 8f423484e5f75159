"""Checkpoints: a build killed at a random point and resumed equals an uninterrupted one."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from respgrid.cli import main
from respgrid.core.grid import GridSpec
from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError, StateFormatError
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.tiles import GridRecipe, TiledGrid
from respgrid.pipeline.checkpoint import (
    BuildPlan,
    CheckpointPolicy,
    ReadingBatch,
    build_in_chunks,
    grid_from_state,
    input_fingerprint,
    load_checkpoint,
    save_checkpoint,
)
from respgrid.store.state import read_state, write_state

SONAR = SonarModel(max_range=5.0)


def _batch(count: int, seed: int = 0) -> ReadingBatch:
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.normal(0.0, 0.02, (count, 2)), axis=0)
    r = rng.uniform(0.2, 6.0, count)
    return ReadingBatch.of(
        walk[:, 0], walk[:, 1], rng.uniform(0, 2 * np.pi, count), r, t=np.arange(count) * 0.01
    )


def _write_csv(path: Path, batch: ReadingBatch) -> Path:
    assert batch.t is not None
    rows = np.column_stack([batch.t, batch.x, batch.y, batch.theta, batch.r])
    np.savetxt(path, rows, delimiter=",", header="t,x,y,theta,range", comments="", fmt="%.9g")
    return path


def _same_state(a: ResponseGrid, b: ResponseGrid) -> None:
    assert a.spec == b.spec
    for name, arr in a.layers().items():
        np.testing.assert_array_equal(b.layers()[name], arr, err_msg=name)
    np.testing.assert_array_equal(a.coverage_bits(), b.coverage_bits())
    assert (a.used, a.skipped, a.clipped, a.time) == (b.used, b.skipped, b.clipped, b.time)


@pytest.mark.parametrize("bounds", [None, "-6,-6,6,6"])
def test_sigkill_at_a_random_point_then_resume_equals_an_uninterrupted_build(
    tmp_path: Path, bounds: str | None
) -> None:
    csv = _write_csv(tmp_path / "run.csv", _batch(20_000))
    common = ["--method", "dempster-shafer", "--resolution", "0.05", "--max-range", "5"]
    common += [] if bounds is None else [f"--bounds={bounds}"]
    assert main(["build", str(csv), "--out", str(tmp_path / "ref"), *common]) == 0
    prefix = tmp_path / "killed"
    checkpoint = tmp_path / "killed.checkpoint.npz"
    args = ["build", str(csv), "--out", str(prefix), *common, "--checkpoint-every", "50"]
    seed = random.randrange(2**32)
    delay = random.Random(seed).uniform(0.0, 2.0)
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}  # slower, so the kill lands mid-build
    proc = subprocess.Popen(
        [sys.executable, "-m", "respgrid.cli", *args],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        while not checkpoint.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(delay)
        assert proc.poll() is None, f"the build finished before the kill (seed {seed})"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    done = load_checkpoint(checkpoint).done
    assert 0 < done < 20_000, f"seed {seed}"
    assert not (tmp_path / "killed.npz").exists()
    # The policy is not part of the fingerprint: resume with rarer checkpoints.
    assert main([*args, "--resume", "--checkpoint-every", "50000"]) == 0
    assert not checkpoint.exists()  # removed once the outputs are written
    _same_state(ResponseGrid.load(tmp_path / "ref.npz"), ResponseGrid.load(f"{prefix}.npz"))
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    assert leftovers == []


@pytest.mark.parametrize("method", ["bayes", "dempster-shafer", "winner-take-all"])
@pytest.mark.parametrize("tiled", [True, False])
def test_resume_in_process_is_bit_identical(tmp_path: Path, method: str, tiled: bool) -> None:
    batch = _batch(3000, seed=1)
    bounds = None if tiled else GridSpec.from_bounds(-5, -5, 5, 5, resolution=0.05)
    recipe = GridRecipe(
        resolution=0.05, sonar=SONAR, method=method, tile_cells=64, bounds=bounds, hits=True
    )
    reference = recipe.make()
    build_in_chunks(reference, batch)
    policy = CheckpointPolicy(path=tmp_path / "c.npz", every_readings=700)
    partial = recipe.make()
    build_in_chunks(partial, batch.part(0, 1234), BuildPlan(fingerprint="f", policy=policy))
    saved = load_checkpoint(tmp_path / "c.npz", fingerprint="f")
    assert saved.done == 1234
    plan = BuildPlan(fingerprint="f", policy=policy, start=saved.done, chunk=100)
    assert build_in_chunks(saved.grid, batch, plan) == 3000
    assert load_checkpoint(tmp_path / "c.npz").done == 3000
    a = reference.to_grid() if isinstance(reference, TiledGrid) else reference
    grid = saved.grid
    b = grid.to_grid(a.spec) if isinstance(grid, TiledGrid) else grid
    _same_state(a, b)
    np.testing.assert_array_equal(a.hits(), b.hits())


def test_checkpoints_by_time(tmp_path: Path) -> None:
    batch = _batch(400)
    policy = CheckpointPolicy(path=tmp_path / "c.npz", every_seconds=1e-9)
    grid = TiledGrid(0.05, SONAR, tile_cells=64)
    build_in_chunks(grid, batch, BuildPlan(fingerprint="x", policy=policy, chunk=100))
    assert load_checkpoint(tmp_path / "c.npz", fingerprint="x").grid.used == 400


def test_resume_refuses_other_input_or_options(tmp_path: Path) -> None:
    csv = _write_csv(tmp_path / "run.csv", _batch(300))
    args = ["build", str(csv), "--out", str(tmp_path / "m"), "--checkpoint-every", "100"]
    grid = TiledGrid(0.04, SonarModel(), tile_cells=256)
    save_checkpoint(tmp_path / "m.checkpoint.npz", grid, done=100, fingerprint="sha256:other")
    assert main([*args, "--resume"]) == 1
    assert not (tmp_path / "m.npz").exists()
    # No checkpoint: --resume starts from the first reading.
    (tmp_path / "m.checkpoint.npz").unlink()
    assert main([*args, "--resume"]) == 0
    assert ResponseGrid.load(tmp_path / "m.npz").used == 300


def test_cli_refuses_checkpoints_with_a_fleet(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv = _write_csv(tmp_path / "run.csv", _batch(10))
    args = ["build", str(csv), "--out", str(tmp_path / "m"), "--workers", "2", "--resume"]
    assert main(args) == 1
    assert "apply to one-process builds" in capsys.readouterr().err


def test_corrupt_foreign_and_mismatched_checkpoints_are_refused(tmp_path: Path) -> None:
    grid = TiledGrid(0.05, SONAR, tile_cells=16)
    grid.update(0.0, 0.0, 0.0, 1.0)
    path = save_checkpoint(tmp_path / "c.npz", grid, done=1, fingerprint="sha256:abc")
    with pytest.raises(StateFormatError, match=r"written for other input or options"):
        load_checkpoint(path, fingerprint="sha256:def")
    blob = bytearray(path.read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    (tmp_path / "flipped.npz").write_bytes(bytes(blob))
    with pytest.raises(StateFormatError, match=r"checksum mismatch|corrupt|not a valid array"):
        load_checkpoint(tmp_path / "flipped.npz")
    (tmp_path / "cut.npz").write_bytes(path.read_bytes()[:200])
    with pytest.raises(StateFormatError, match=r"not an \.npz archive|corrupt|truncated"):
        load_checkpoint(tmp_path / "cut.npz")
    (tmp_path / "text.npz").write_text("hello", encoding="utf-8")
    with pytest.raises(StateFormatError, match=r"not a respgrid state file"):
        load_checkpoint(tmp_path / "text.npz")
    grid.save(tmp_path / "map.npz")
    with pytest.raises(
        StateFormatError, match=r"not a checkpoint \(kind 'tiled'.*cannot be resumed"
    ):
        load_checkpoint(tmp_path / "map.npz")
    meta, arrays = read_state(path)
    for key in ("format", "version", "checksum"):
        meta.pop(key)
    write_state(tmp_path / "neg.npz", {**meta, "done": -3}, arrays)
    with pytest.raises(StateFormatError, match=r"invalid checkpoint: done must be >= 0"):
        load_checkpoint(tmp_path / "neg.npz")
    write_state(tmp_path / "nodone.npz", {k: v for k, v in meta.items() if k != "done"}, arrays)
    with pytest.raises(StateFormatError, match=r"incomplete or invalid checkpoint: 'done'"):
        load_checkpoint(tmp_path / "nodone.npz")
    write_state(tmp_path / "kind.npz", {**meta, "grid_meta": {"kind": "hex"}}, arrays)
    with pytest.raises(StateFormatError, match=r"unknown grid kind 'hex'"):
        load_checkpoint(tmp_path / "kind.npz")
    fixed_meta = {"kind": "fixed", "grid": {"resolution": 0.1}}
    with pytest.raises(StateFormatError, match=r"incomplete or invalid grid metadata"):
        grid_from_state(fixed_meta, {}, "x")
    bad_sonar = {
        "kind": "fixed",
        "method": "bayes",
        "directions": 0,
        "coverage": True,
        "hits": False,
        "grid": GridSpec(resolution=0.1, shape=(2, 2)).to_dict(),
        "sonar": SONAR.to_dict(),
    }
    with pytest.raises(StateFormatError, match=r"invalid grid metadata: directions"):
        grid_from_state(bad_sonar, {}, "x")
    fixed = ResponseGrid(GridSpec(resolution=0.1, shape=(2, 2)), SONAR)
    fpath = save_checkpoint(tmp_path / "f.npz", fixed, done=0, fingerprint="")
    fmeta, farrays = read_state(fpath)
    gm = fmeta["grid_meta"]
    with pytest.raises(StateFormatError, match=r"array 'log_odds' should be \(8, 2, 2\) float32"):
        grid_from_state(gm, {**farrays, "log_odds": np.zeros((1,), np.float32)}, "x")
    with pytest.raises(StateFormatError, match=r"unexpected arrays \['zz'\] in a checkpoint"):
        grid_from_state(gm, {**farrays, "zz": np.zeros(1)}, "x")


def test_plans_policies_and_batches_validate() -> None:
    with pytest.raises(ConfigError, match=r"every_readings must be an integer >= 1 \(got 0\)"):
        CheckpointPolicy(path=Path("c"), every_readings=0)
    with pytest.raises(ConfigError, match=r"every_seconds must be a finite time > 0 s"):
        CheckpointPolicy(path=Path("c"), every_seconds=float("nan"))
    with pytest.raises(ConfigError, match=r"needs every_readings or every_seconds"):
        CheckpointPolicy(path=Path("c"))
    with pytest.raises(ConfigError, match=r"build start must be >= 0 \(got -1\)"):
        BuildPlan(start=-1)
    with pytest.raises(ConfigError, match=r"build chunk must be >= 1 \(got 0\)"):
        BuildPlan(chunk=0)
    with pytest.raises(ConfigError, match=r"ReadingBatch: r has shape \(2,\), x has \(1,\)"):
        ReadingBatch.of([0.0], [0.0], [0.0], [1.0, 2.0])
    with pytest.raises(ConfigError, match=r"ReadingBatch: 2 sonar models for 1 readings"):
        ReadingBatch.of([0.0], [0.0], [0.0], [1.0], models=[SONAR, SONAR])
    grid = TiledGrid(0.05, SONAR)
    with pytest.raises(ConfigError, match=r"cannot resume at reading 5: the input holds only 1"):
        build_in_chunks(grid, ReadingBatch.of([0.0], [0.0], [0.0], [1.0]), BuildPlan(start=5))
    a = input_fingerprint([np.zeros(2), None], {"k": 1})
    assert a != input_fingerprint([np.zeros(2), None], {"k": 2})
