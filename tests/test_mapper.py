from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import respgrid
from respgrid import (
    ConfigError,
    GridSpec,
    OutputExistsError,
    ReadingError,
    ResponseGrid,
    SonarModel,
    StateFormatError,
)
from respgrid.core.params import PARAM_COLUMNS
from respgrid.fusion import get_rule, kernels
from respgrid.mapping import batching
from respgrid.mapping import mapper as mapper_module

SPEC = GridSpec.from_bounds(0.0, 0.0, 4.0, 4.0, resolution=0.04)
METHODS = ("bayes", "dempster-shafer", "winner-take-all")


def _random_readings(count: int, seed: int = 0) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    return (
        rng.uniform(0.2, 3.8, count),
        rng.uniform(0.2, 3.8, count),
        rng.uniform(-math.pi, math.pi, count),
        rng.uniform(0.3, 3.0, count),
    )


def _params(method: str, readings: tuple[np.ndarray, ...]) -> np.ndarray:
    """The kernels' parameter rows of the readings, as a grid of SPEC with 8 bins packs them."""
    packing = batching.Packing.for_grid(SPEC, get_rule(method), 8, SonarModel())
    return batching.pack_batch(packing, batching.BatchReadings(*readings))[0]


def test_public_api_is_pinned() -> None:
    assert respgrid.__all__ == sorted(respgrid.__all__)
    assert set(respgrid.__all__) >= {
        "GridSpec",
        "SonarModel",
        "ResponseGrid",
        "UpdateSummary",
        "RespgridError",
        "direction_bin",
    }


def test_contract_snippet() -> None:
    spec = respgrid.GridSpec.from_bounds(0.0, 0.0, 4.0, 4.0, resolution=0.04)
    sonar = respgrid.SonarModel(beam_width=math.radians(20), max_range=10.0, min_range=0.1)
    for method in METHODS:
        grid = respgrid.ResponseGrid(spec, sonar, method=method, directions=8)
        grid.update(0.5, 2.0, 0.0, 2.0)
        summary = grid.update_many([0.5, 0.6], [2.0, 2.1], [0.1, 0.2], [2.0, math.inf])
        assert summary == (2, 0, 1)
        assert grid.occupancy().shape == spec.shape
        assert grid.occupancy().dtype == np.float64
        assert grid.responses().shape == (8, *spec.shape)
        assert isinstance(grid.layers(), dict)
        assert grid.direction_bin(0.0) == 0


def test_layer_names_per_method() -> None:
    names = {m: set(ResponseGrid(SPEC, None, m, 4).layers()) for m in METHODS}
    assert names["bayes"] == {"log_odds"}
    assert names["dempster-shafer"] == {
        "w_response",
        "w_no_response",
        "m_response",
        "m_no_response",
    }
    assert names["winner-take-all"] == {"ev_response", "ev_no_response"}
    layer = ResponseGrid(SPEC, None, "bayes", 4).layers()["log_odds"]
    assert layer.shape == (4, *SPEC.shape)
    with pytest.raises(ValueError, match="read-only"):
        layer[0, 0, 0] = 1.0


def test_memory_per_cell_as_the_paper_states() -> None:
    for n in (1, 8, 16):
        assert ResponseGrid(SPEC, None, "bayes", n, coverage=False).state_bytes_per_cell == 4 * (
            n + 1
        )
        for m in ("dempster-shafer", "winner-take-all"):
            assert ResponseGrid(SPEC, None, m, n).state_bytes_per_cell == 4 * (2 * n + 1)
    grid = ResponseGrid(SPEC, None, "bayes", 16, coverage=True, hits=True)
    assert grid.extra_bytes_per_cell == 2 + 4


def test_update_many_counts_invalid_and_ignored() -> None:
    grid = ResponseGrid(SPEC, SonarModel(no_echo="ignore"), "bayes", 8)
    summary = grid.update_many(
        [1.0, 1.0, 1.0, 1.0, 1.0, math.nan, 1.0],
        [1.0] * 7,
        [0.0] * 7,
        [1.0, math.nan, -2.0, 0.05, math.inf, 1.0, 12.0],
    )
    assert summary == (1, 6, 0)
    assert (grid.used, grid.skipped) == (1, 6)


def test_update_many_reports_clipped_cones() -> None:
    grid = ResponseGrid(SPEC, None, "bayes", 8)
    summary = grid.update_many([1.0, 3.5, -5.0], [2.0, 2.0, -5.0], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0])
    assert summary == (3, 0, 2)


def test_update_rejects_invalid_readings() -> None:
    grid = ResponseGrid(SPEC, None, "bayes", 8)
    with pytest.raises(ReadingError, match=r"invalid range nan m: must be >= min_range \(0.1 m\)"):
        grid.update(1.0, 1.0, 0.0, math.nan)
    with pytest.raises(ReadingError, match="invalid range -1.0 m"):
        grid.update(1.0, 1.0, 0.0, -1.0)
    with pytest.raises(ReadingError, match="invalid range 0.05 m"):
        grid.update(1.0, 1.0, 0.0, 0.05)
    with pytest.raises(ReadingError, match=r"reading pose must be finite \(got x=inf"):
        grid.update(math.inf, 1.0, 0.0, 1.0)
    with pytest.raises(ReadingError, match="reading time must be finite"):
        grid.update(1.0, 1.0, 0.0, 1.0, t=math.nan)
    assert grid.used == 0


def test_update_many_validates_shapes_and_models() -> None:
    grid = ResponseGrid(SPEC, None, "bayes", 8)
    with pytest.raises(ConfigError, match=r"update_many: y has shape \(1,\), x has \(2,\)"):
        grid.update_many([1.0, 2.0], [1.0], [0.0, 0.0], [1.0, 1.0])
    with pytest.raises(ConfigError, match="update_many: t has shape"):
        grid.update_many([1.0], [1.0], [0.0], [1.0], t=[0.0, 1.0])
    with pytest.raises(ConfigError, match="got 1 sonar models for 2 readings"):
        grid.update_many([1.0, 2.0], [1.0, 1.0], [0.0, 0.0], [1.0, 1.0], sonar=[SonarModel()])
    with pytest.raises(ConfigError, match=r"update_many: sonar\[0\] is not a SonarModel"):
        grid.update_many([1.0], [1.0], [0.0], [1.0], sonar=["x"])  # type: ignore[list-item]


def test_constructor_validation() -> None:
    with pytest.raises(
        ConfigError,
        match="unknown method 'elfes'; valid methods: 'bayes', 'dempster-shafer', "
        "'winner-take-all'",
    ):
        ResponseGrid(SPEC, None, "elfes", 8)
    with pytest.raises(ConfigError, match=r"directions must be in 1..1024 \(got 0\)"):
        ResponseGrid(SPEC, None, "bayes", 0)
    with pytest.raises(ConfigError, match="directions must be an integer"):
        ResponseGrid(SPEC, None, "bayes", 2.5)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="spec must be a GridSpec"):
        ResponseGrid((10, 10), None, "bayes", 8)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="sonar must be a SonarModel"):
        ResponseGrid(SPEC, "polaroid", "bayes", 8)  # type: ignore[arg-type]


def test_grid_too_large_for_memory(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(mapper_module, "_available_memory", lambda: 100_000)
    with pytest.raises(
        ConfigError, match=r"a 100 x 100 grid \(0.04 m cells\) with bayes, n = 8 needs 0.00 GB"
    ):
        ResponseGrid(SPEC, None, "bayes", 8)
    huge = GridSpec(resolution=0.001, shape=(200_000, 200_000))
    monkeypatch.setattr(mapper_module, "_available_memory", lambda: 24 * 10**9)
    with pytest.raises(ConfigError, match=r"needs 1480.00 GB, more than the 24.00 GB"):
        ResponseGrid(huge, None, "bayes", 8)


def test_coverage_and_hits() -> None:
    grid = ResponseGrid(SPEC, None, "bayes", 4, hits=True)
    grid.update(1.0, 2.0, 0.0, 1.5)
    grid.update(1.0, 2.0, 0.0, 1.5)
    grid.update(3.0, 2.0, math.pi, 1.5)  # another bin over the same middle cells
    cov = grid.coverage()
    row, col = SPEC.to_cell(2.0, 2.0)
    assert cov[row, col] == 0.5
    assert grid.hits()[row, col] == 3
    assert cov.max() == 0.5
    bits = grid.coverage_bits()
    assert bits[:, row, col].tolist() == [True, False, True, False]
    plain = ResponseGrid(SPEC, None, "bayes", 4, coverage=False)
    with pytest.raises(ConfigError, match="coverage=False"):
        plain.coverage()
    with pytest.raises(ConfigError, match="coverage=False"):
        plain.coverage_bits()
    with pytest.raises(ConfigError, match="hits=False"):
        plain.hits()


def test_coverage_tracks_bins_beyond_eight() -> None:
    grid = ResponseGrid(SPEC, None, "dempster-shafer", 16)
    grid.update(1.0, 2.0, math.radians(350.0), 1.0)  # bin 15
    bits = grid.coverage_bits()
    assert bits[15].any()
    assert not bits[:15].any()


@pytest.mark.parametrize("method", METHODS)
def test_parallel_kernel_equals_serial_bit_for_bit(method: str) -> None:
    x, y, theta, r = _random_readings(3000, seed=5)
    grid = ResponseGrid(SPEC, None, method, 8, hits=True)
    grid.update_many(x, y, theta, r)  # parallel path (>= 2048 readings) where threads > 1
    serial = ResponseGrid(SPEC, None, method, 8, hits=True)
    for start in range(0, 3000, 200):  # batches below the parallel threshold: serial
        serial.update_many(
            x[start : start + 200],
            y[start : start + 200],
            theta[start : start + 200],
            r[start : start + 200],
        )
    for name, layer in grid.layers().items():
        np.testing.assert_array_equal(layer, serial.layers()[name])
    np.testing.assert_array_equal(grid.hits(), serial.hits())
    np.testing.assert_array_equal(grid.coverage_bits(), serial.coverage_bits())


def test_parallel_kernel_independent_of_worker_count() -> None:
    x, y, theta, r = _random_readings(500, seed=9)
    grid = ResponseGrid(SPEC, None, "winner-take-all", 8)
    params = _params("winner-take-all", (x, y, theta, r))
    results = []
    for workers in (1, 2, 3, 7):
        a = np.zeros((8, *SPEC.shape), dtype=np.float32)
        b = np.zeros_like(a)
        cov = np.zeros((1, *SPEC.shape), dtype=np.uint8)
        hits = np.zeros(SPEC.shape, dtype=np.uint32)
        kernels.apply_parallel(
            kernels.WINNER_TAKE_ALL,
            params,
            grid._grid_params,
            kernels.State(a, b),
            kernels.Layers(cov, hits, True, True),
            kernels.Threads(workers, 4),
        )
        results.append((a, b, cov, hits))
    for other in results[1:]:
        for u, v in zip(results[0], other, strict=True):
            np.testing.assert_array_equal(u, v)
    assert results[0][3].sum() > 0


@pytest.mark.parametrize("code", [kernels.BAYES, kernels.DEMPSTER_SHAFER, kernels.WINNER_TAKE_ALL])
def test_every_compiled_variant_gives_the_same_state(code: int) -> None:
    # Each (method, layers, threads) is its own compiled kernel: the optional layers must
    # not change the fusion state, and each layer must not depend on the other.
    x, y, theta, r = _random_readings(400, seed=13)
    method = {kernels.BAYES: "bayes", kernels.DEMPSTER_SHAFER: "dempster-shafer"}.get(
        code, "winner-take-all"
    )
    params = _params(method, (x, y, theta, r))
    grid = ResponseGrid(SPEC, None, method, 8)._grid_params
    results = {}
    for use in ((False, False), (True, False), (False, True), (True, True)):
        for parallel in (False, True):
            a = np.zeros((8, *SPEC.shape), dtype=np.float32)
            b = np.zeros_like(a)
            cov = np.zeros((1, *SPEC.shape), dtype=np.uint8)
            hits = np.zeros(SPEC.shape, dtype=np.uint32)
            state, layers = kernels.State(a, b), kernels.Layers(cov, hits, *use)
            if parallel:
                threads = kernels.Threads(2, 4)
                kernels.apply_parallel(code, params, grid, state, layers, threads)
            else:
                kernels.apply_serial(code, params, grid, state, layers)
            results[use, parallel] = (a, b, cov, hits)
    full = results[(True, True), False]
    assert full[2].any()
    assert full[3].sum() > 0
    for (use, _), (a, b, cov, hits) in results.items():
        np.testing.assert_array_equal(a, full[0])
        np.testing.assert_array_equal(b, full[1])
        np.testing.assert_array_equal(cov, full[2] if use[0] else 0)
        np.testing.assert_array_equal(hits, full[3] if use[1] else 0)


def test_kernel_refuses_an_unknown_method_code() -> None:
    params = np.zeros((0, len(PARAM_COLUMNS)))
    a = np.zeros((1, 2, 2), dtype=np.float32)
    cov, hits = np.zeros((1, 2, 2), dtype=np.uint8), np.zeros((2, 2), dtype=np.uint32)
    layers = kernels.Layers(cov, hits, True, True)
    with pytest.raises(ValueError, match="unknown method code 7"):
        kernels.apply_serial(7, params, np.array([0.0, 0.0, 1.0]), kernels.State(a, a), layers)


@pytest.mark.parametrize("method", METHODS)
def test_save_load_round_trip(tmp_path: Path, method: str) -> None:
    x, y, theta, r = _random_readings(200, seed=1)
    grid = ResponseGrid(SPEC, SonarModel(alpha="per-cell"), method, 8, hits=True)
    grid.update_many(x, y, theta, r, t=np.arange(200.0))
    path = grid.save(tmp_path / "map.npz")
    loaded = ResponseGrid.load(path)
    assert (loaded.method, loaded.directions, loaded.spec, loaded.sonar) == (
        grid.method,
        grid.directions,
        grid.spec,
        grid.sonar,
    )
    assert (loaded.used, loaded.skipped, loaded.clipped, loaded.time) == (
        200,
        0,
        grid.clipped,
        199.0,
    )
    for name, layer in grid.layers().items():
        np.testing.assert_array_equal(layer, loaded.layers()[name])
    np.testing.assert_array_equal(loaded.occupancy(), grid.occupancy())
    np.testing.assert_array_equal(loaded.coverage(), grid.coverage())
    np.testing.assert_array_equal(loaded.hits(), grid.hits())
    with pytest.raises(OutputExistsError, match="exists; pass overwrite"):
        grid.save(path)
    grid.save(path, overwrite=True)


def test_load_refuses_bad_files(tmp_path: Path) -> None:
    with pytest.raises(StateFormatError, match="no such file"):
        ResponseGrid.load(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip at all")
    with pytest.raises(StateFormatError, match=r"not a respgrid state file \(not an .npz archive"):
        ResponseGrid.load(junk)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, a=np.zeros(3))
    with pytest.raises(StateFormatError, match="no __meta__ member"):
        ResponseGrid.load(foreign)
    grid = ResponseGrid(SPEC, None, "bayes", 4)
    grid.update(1.0, 1.0, 0.0, 1.0)
    good = grid.save(tmp_path / "good.npz")
    blob = bytearray(good.read_bytes())
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(bytes(blob[: len(blob) // 2]))
    with pytest.raises(StateFormatError, match="not a respgrid state file|corrupt|truncated"):
        ResponseGrid.load(truncated)
    # Flip bytes in the middle of the log-odds data: the checksum catches it.
    idx = blob.find(b"log_odds.npy")
    assert idx > 0
    flipped = bytearray(blob)
    flipped[idx + 2000] ^= 0xFF
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(bytes(flipped))
    with pytest.raises(StateFormatError, match="checksum mismatch|corrupt"):
        ResponseGrid.load(corrupt)


def test_load_refuses_an_unparsable_array_header(tmp_path: Path) -> None:
    # Found by the fuzzer: numpy tokenizes the .npy header, and an unclosed tuple raised
    # tokenize.TokenError, not one of our errors.
    import io
    import zipfile

    header = b"{'descr': '<f4', 'fortran_order': False, 'shape': (3,"
    header += b" " * (63 - len(header)) + b"\n"
    member = b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header + bytes(12)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr("__meta__.npy", member)
    path = tmp_path / "hostile.npz"
    path.write_bytes(buffer.getvalue())
    with pytest.raises(StateFormatError, match=r"member '__meta__.npy' is not a valid array"):
        ResponseGrid.load(path)
