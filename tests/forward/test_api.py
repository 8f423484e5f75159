"""The public contract of the forward map: forward_map, ForwardMap, its files and refusals."""

from __future__ import annotations

import math
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from respgrid import (
    ConfigError,
    ForwardMap,
    ForwardOptions,
    GridSpec,
    OutputExistsError,
    ResponseGrid,
    SonarModel,
    StateFormatError,
    forward_map,
)
from respgrid.evaluate import evaluate_map, no_evidence_value
from respgrid.forward.kernels import _window_sums, answer_table, face_table
from respgrid.forward.model import (
    AnswerModel,
    continuity_log_prior,
    fit_answer_model,
    sweep_visibility,
)
from respgrid.forward.store import write_forward
from respgrid.mapping.freespace import FreeSpaceThresholds

SPEC = GridSpec.from_bounds(0.0, 0.0, 3.0, 2.0, resolution=0.05)


def _box_log() -> tuple[list[float], ...]:
    """A sensor at (1, 1) in a 3 x 2 m box, turning on the spot: ranges to the walls."""
    x, y, th, r = [], [], [], []
    for i in range(72):
        a = math.radians(5.0 * i)
        c, s = math.cos(a), math.sin(a)
        d = min(
            (3.0 - 1.0) / c if c > 1e-9 else math.inf,
            -1.0 / c if c < -1e-9 else math.inf,
            1.0 / s if s > 1e-9 else math.inf,
            -1.0 / s if s < -1e-9 else math.inf,
        )
        x.append(1.0), y.append(1.0), th.append(a), r.append(d if i % 9 else math.inf)
    return x, y, th, r


@pytest.fixture(scope="module")
def fmap() -> ForwardMap:
    return forward_map(SPEC, SonarModel(max_range=5.0), *_box_log(), seed=7)


def test_occupancy_is_a_probability_map(fmap: ForwardMap) -> None:
    occ = fmap.occupancy()
    assert occ.shape == SPEC.shape
    assert occ.dtype == np.float64
    assert np.all((occ >= 0.0) & (occ <= 1.0))
    assert np.all(occ[~fmap.observed()] == 0.5)
    assert fmap.observed().any()
    assert not fmap.observed().all()
    assert fmap.iterations == fmap.report.iterations >= 1
    assert len(fmap.report.log_likelihood) == fmap.iterations
    assert fmap.seed == 7
    assert fmap.used == 72
    assert fmap.skipped == 0
    assert "iterations" in repr(fmap)
    assert np.allclose(fmap.orientation().sum(axis=0), 1.0)
    assert fmap.responses().shape == (8, *SPEC.shape)
    assert np.all((fmap.coverage() >= 0.0) & (fmap.coverage() <= 1.0))


def test_builds_are_deterministic(fmap: ForwardMap) -> None:
    again = forward_map(SPEC, SonarModel(max_range=5.0), *_box_log(), seed=7)
    assert np.array_equal(again.occupancy(), fmap.occupancy())
    assert again.iterations == fmap.iterations


def test_per_reading_models_and_skipped_readings() -> None:
    x, y, th, r = _box_log()
    r[3] = float("nan")
    models = [SonarModel(max_range=5.0)] * len(x)
    built = forward_map(SPEC, models, x, y, th, r)
    assert built.skipped == 1
    assert built.used == 71


def test_save_load_round_trip(fmap: ForwardMap, tmp_path: Path) -> None:
    path = fmap.save(tmp_path / "f.npz")
    back = ForwardMap.load(path)
    assert np.array_equal(back.occupancy(), fmap.occupancy())
    assert back.report == fmap.report
    assert back.options == fmap.options
    assert back.spec == fmap.spec
    assert back.sonar == fmap.sonar
    assert back.seed == 7
    with pytest.raises(OutputExistsError, match="exists; pass overwrite"):
        fmap.save(path)
    fmap.save(path, overwrite=True)


def test_the_two_kinds_of_state_refuse_each_other(fmap: ForwardMap, tmp_path: Path) -> None:
    forward = fmap.save(tmp_path / "f.npz")
    with pytest.raises(StateFormatError, match=r"a forward map.*ForwardMap\.load"):
        ResponseGrid.load(forward)
    grid = ResponseGrid(SPEC)
    response = grid.save(tmp_path / "g.npz")
    with pytest.raises(StateFormatError, match=r"not a forward map.*ResponseGrid\.load"):
        ForwardMap.load(response)


def test_load_refuses_inconsistent_files(fmap: ForwardMap, tmp_path: Path) -> None:
    arrays = fmap.arrays()
    meta = {"grid": SPEC.to_dict()}
    write_forward(tmp_path / "meta.npz", meta, arrays)
    with pytest.raises(StateFormatError, match="incomplete or invalid metadata"):
        ForwardMap.load(tmp_path / "meta.npz")
    good = ForwardMap.load(fmap.save(tmp_path / "ok.npz"))
    full_meta = {
        "grid": SPEC.to_dict(),
        "sonar": good.sonar.to_dict(),
        "counts": {"used": 1, "skipped": 0},
        "seed": 0,
        "options": {"orientations": 3},
        "report": {},
    }
    write_forward(tmp_path / "bad-options.npz", full_meta, arrays)
    with pytest.raises(StateFormatError, match="invalid metadata: orientations"):
        ForwardMap.load(tmp_path / "bad-options.npz")
    arrays["probability"] = arrays["probability"][:-1]
    import json

    from respgrid.store.state import read_state

    meta_ok, _ = read_state(tmp_path / "ok.npz")
    meta_ok.pop("checksum")
    meta_ok.pop("format")
    meta_ok.pop("version")
    write_forward(tmp_path / "shape.npz", meta_ok, arrays)
    with pytest.raises(StateFormatError, match="'probability' should have shape"):
        ForwardMap.load(tmp_path / "shape.npz")
    assert json.dumps(meta_ok)


def _saved_state(fmap: ForwardMap, tmp_path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """``fmap`` saved and read back: the file's metadata (less the fields the writer sets)
    and arrays, the makings of a file of an earlier version."""
    from respgrid.store.state import read_state

    meta, arrays = read_state(fmap.save(tmp_path / "new.npz"))
    for key in ("checksum", "format", "version"):
        meta.pop(key)
    return meta, arrays


def test_a_first_version_file_loads_with_its_options(fmap: ForwardMap, tmp_path: Path) -> None:
    # A file written before the visibility model lacks its options: they read as the first
    # version's (the narrow-cone model from a Bayes n = 8 start, no sweeps, no gain rule).
    meta, arrays = _saved_state(fmap, tmp_path)
    for key in ("visibility", "facing", "start", "start_directions", "sweeps", "gain_tolerance"):
        meta["options"].pop(key)
    write_forward(tmp_path / "old.npz", meta, arrays)
    old = ForwardMap.load(tmp_path / "old.npz")
    assert not old.options.visibility
    assert not old.options.sweeps
    assert (old.options.start, old.options.start_directions) == ("bayes", 8)
    assert old.options.gain_tolerance == 0.0
    assert ForwardMap.load(tmp_path / "new.npz").options == fmap.options
    # responses() reads the facing window of the model the map was built with.
    assert old.responses().shape == fmap.responses().shape == (8, *SPEC.shape)


def test_a_second_version_file_loads_without_the_continuity_prior(
    fmap: ForwardMap, tmp_path: Path
) -> None:
    # A file written before the continuity prior lacks its option: it reads as 0 (off), and
    # the file's other options stay as written.
    meta, arrays = _saved_state(fmap, tmp_path)
    meta["options"].pop("continuity")
    write_forward(tmp_path / "second.npz", meta, arrays)
    second = ForwardMap.load(tmp_path / "second.npz")
    assert second.options.continuity == 0.0
    assert fmap.options.continuity == 2.0
    assert second.options == ForwardOptions(**{**asdict(fmap.options), "continuity": 0.0})


def test_forward_is_not_a_response_grid_method() -> None:
    with pytest.raises(ConfigError, match=r"not a fusion method.*respgrid\.forward_map"):
        ResponseGrid(SPEC, method="forward")


def test_evaluate_and_thresholds_know_the_forward_map(fmap: ForwardMap) -> None:
    assert no_evidence_value("forward") == 0.5
    truth = np.zeros(SPEC.shape, dtype=bool)
    truth[:, -1] = True
    metrics = evaluate_map(fmap.occupancy(), "forward", occupied=truth, seen=fmap.observed())
    assert 0.0 <= metrics.f1 <= 1.0
    th = FreeSpaceThresholds.for_method("forward")
    assert (th.occupied, th.free) == (0.5, 0.1)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: forward_map("grid", None, [0.0], [0.0], [0.0], [1.0]), "spec must be a GridSpec"),  # type: ignore[arg-type]
        (lambda: forward_map(SPEC, None, [0.0], [0.0], [0.0], [1.0], seed=1.5), "seed must be"),  # type: ignore[arg-type]
        (lambda: forward_map(SPEC, None, [0.0, 1.0], [0.0], [0.0], [1.0]), r"y has shape \(1,\)"),
        (lambda: forward_map(SPEC, None, [[0.0]], [0.0], [0.0], [1.0]), "x has shape"),
        (
            lambda: forward_map(SPEC, [SonarModel()] * 2, [0.0], [0.0], [0.0], [1.0]),
            "got 2 sonar models for 1 readings",
        ),
        (
            lambda: forward_map(SPEC, ["sonar"], [0.0], [0.0], [0.0], [1.0]),  # type: ignore[list-item]
            "sonar must be a SonarModel or a sequence",
        ),
    ],
)
def test_forward_map_refuses_bad_input(call: object, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        call()  # type: ignore[operator]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"orientations": 4}, r"orientations must be an integer in 8\.\.90"),
        ({"max_iterations": 0}, "max_iterations must be an integer >= 1"),
        ({"prior": 1.0}, r"prior must be in \(0, 1\)"),
        ({"eps_cause": 0.0}, r"eps_cause must be in \(0, 1\)"),
        ({"damping": 0.0}, r"damping must be in \(0, 1\]"),
        ({"initial_critical_angle": 2.0}, r"initial_critical_angle must be in \(0, pi/2\)"),
        ({"sigma0": -1.0}, "sigma0 must be a finite value >= 0"),
        ({"start": "classic"}, "start must be one of bayes, dempster-shafer, winner-take-all"),
        ({"start_directions": 4}, "start_directions must be 1, 8 or 16"),
        ({"visibility": 1}, "visibility must be True or False"),
        ({"sweeps": 1}, "sweeps must be True or False"),
        ({"gain_tolerance": -1.0}, "gain_tolerance must be >= 0"),
        ({"facing": 1.0}, r"facing must be in \(0, pi/4\) rad"),
        ({"continuity": -0.5}, "continuity must be a finite value >= 0"),
        ({"continuity": math.inf}, "continuity must be a finite value >= 0"),
        ({"range_per_cell": 1}, "range_per_cell must be True or False"),
        ({"cell_noise": -0.1}, r"cell_noise must be in \[0, 2\]"),
        ({"cell_noise": math.nan}, r"cell_noise must be in \[0, 2\]"),
        ({"pose_graph": 0}, "pose_graph must be 1 or 2"),
        ({"pose_graph": True}, "pose_graph must be 1 or 2"),
        ({"fuse": "classic"}, "fuse must be none or one of bayes, dempster-shafer"),
        ({"fuse_directions": 2}, "fuse_directions must be 1, 8 or 16"),
        ({"fuse_weight": 1.5}, r"fuse_weight must be in \[0, 1\]"),
        ({"fuse_weight": True}, r"fuse_weight must be in \[0, 1\]"),
    ],
)
def test_options_validate(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        ForwardOptions(**kwargs)  # type: ignore[arg-type]


def test_window_sums_match_the_definition() -> None:
    rng = np.random.default_rng(3)
    values = rng.random(36)
    out = np.empty(36)
    for gamma in (1, 2, 5, 12):
        _window_sums(values, gamma, out)
        for k in range(36):
            want = sum(values[(k + d) % 36] for d in range(-(gamma - 1), gamma))
            assert out[k] == pytest.approx(want)


def test_answer_table_by_hand() -> None:
    # One cell, p = 0.5, all its specular mass on normal bin 0 of 8, omni 0.2: a ray along the
    # normal gets 0.5 (0.8 * 0.9 + 0.2 * 0.3), one 90 degrees off 0.5 (0.8 * 0.05 + 0.2 * 0.3).
    orient = np.zeros((9, 1, 1))
    orient[0], orient[8] = 0.8, 0.2
    out = np.zeros((8, 1, 1))
    answer_table(np.full((1, 1), 0.5), orient, AnswerModel(2, 0.9, 0.05, 0.3), out)
    assert out[0, 0, 0] == pytest.approx(0.5 * (0.8 * 0.9 + 0.2 * 0.3))
    assert out[1, 0, 0] == pytest.approx(0.5 * (0.8 * 0.9 + 0.2 * 0.3))
    assert out[4, 0, 0] == pytest.approx(0.5 * (0.8 * 0.05 + 0.2 * 0.3))


def test_face_table_by_hand() -> None:
    # One cell, p = 0.5, specular mass 0.3 on normal bin 0 and 0.5 on bin 3 of 8 (omni 0.2):
    # with a window of 2 bins (bins within one of the bearing's), a ray of bearing bin 1
    # faces bin 0 only, bin 2 faces bin 3 only, bin 5 neither.
    orient = np.zeros((9, 1, 1))
    orient[0], orient[3], orient[8] = 0.3, 0.5, 0.2
    out = np.zeros((8, 1, 1))
    face_table(np.full((1, 1), 0.5), orient, 2, out)
    assert out[1, 0, 0] == pytest.approx(0.5 * 0.3)
    assert out[2, 0, 0] == pytest.approx(0.5 * 0.5)
    assert out[5, 0, 0] == 0.0
    # The answer model's window: facing_bins in the visibility model, else gamma_bins.
    assert AnswerModel(3, 0.8, 0.05, 0.3, facing_bins=2).window == 2
    assert AnswerModel(3, 0.8, 0.05, 0.3).window == 3


def test_fit_answer_model_finds_the_critical_angle() -> None:
    # 12 bins over pi (15 degrees): answers 70 % within 3 bins (45 degrees), 10 % beyond.
    exposed = np.full(7, 100.0)
    answered = np.array([70.0, 70.0, 70.0, 10.0, 10.0, 10.0, 10.0])
    fitted = fit_answer_model(answered, exposed, (30.0, 100.0), 12)
    assert fitted.gamma_bins == 3
    assert fitted.rho_hi == pytest.approx(0.7)
    assert fitted.rho_lo == pytest.approx(0.1)
    assert fitted.rho_omni == pytest.approx(0.3)
    # Rates are kept within [0.01, 0.8]; with no exposure the defaults stand.
    assert fit_answer_model(np.full(7, 100.0), exposed, (0.0, 0.0), 12).rho_hi == 0.8
    assert fit_answer_model(np.zeros(7), exposed, (0.0, 0.0), 12).rho_omni == 0.3


def test_sweep_visibility_reads_regions_of_constant_range() -> None:
    # 40 sweeps of 7.5 degree steps: a wall answers at 2.0 m over four bearings (22.5 degrees
    # from the first to the last), then other ranges.
    th = np.tile(np.radians([0.0, 7.5, 15.0, 22.5, 90.0, 180.0]), 40)
    r = np.tile([2.0, 2.0, 2.0, 2.005, 3.0, 4.0], 40)
    xy = np.zeros(th.size)
    # The estimate: 0.8 times the 95th percentile of the regions' widths.
    assert sweep_visibility(xy, xy, th, r, 10.0) == pytest.approx(math.radians(0.8 * 22.5))
    # Echoes at the range limit, moves between readings, or too few regions: no estimate.
    assert sweep_visibility(xy, xy, th, np.full(th.size, 10.0), 10.0) is None
    assert sweep_visibility(np.arange(th.size) * 0.1, xy, th, r, 10.0) is None
    assert sweep_visibility(xy, xy, np.zeros(th.size), r, 10.0) is None  # no sweep
    assert sweep_visibility(xy[:30], xy[:30], th[:30], r[:30], 10.0) is None
    assert sweep_visibility(xy[:1], xy[:1], th[:1], r[:1], 10.0) is None


def test_a_swept_log_takes_its_visibility_angle_from_its_sweeps() -> None:
    # A rotating sonar at the centre of a square room of 4 m, 48 readings a sweep: each wall
    # answers while its normal is within 20 degrees of the axis, at its distance: bearings 0,
    # +-7.5 and +-15 degrees about each normal, a region of constant range 30 degrees wide.
    spec = GridSpec.from_bounds(-2.5, -2.5, 2.5, 2.5, resolution=0.1)
    th = np.tile(np.arange(48) * (2.0 * math.pi / 48), 10)
    off = np.abs((th + math.pi / 4) % (math.pi / 2) - math.pi / 4)
    r = np.where(off <= math.radians(20.0), 2.0, math.inf)
    xy = np.zeros(th.size)
    fmap = forward_map(spec, SonarModel(max_range=6.0), xy, xy, th, r)
    assert fmap.report.critical_angle_from == "sweeps"
    assert math.degrees(fmap.report.critical_angle) == pytest.approx(0.8 * 30.0, abs=2.5)
    assert "constant-range sweeps" in fmap.report.lines()[1]
    fixed = forward_map(
        spec, SonarModel(max_range=6.0), xy, xy, th, r, options=ForwardOptions(sweeps=False)
    )
    assert fixed.report.critical_angle_from == "em"


def test_continuity_prior_by_hand() -> None:
    # A wall along x through row 3 (p = 1), free cells (p = 0) elsewhere, K = 4 normal bins
    # of 45 degrees: bins 1 and 2 (67.5 and 112.5 degrees) have their tangents nearest the
    # x axis, bins 0 and 3 (22.5 and 157.5 degrees) nearest the y axis.
    p = np.zeros((7, 6))
    p[3, :] = 1.0
    bonus = continuity_log_prior(p, 4, 0.5)
    assert bonus.shape == (4, 7, 6)
    # On the wall, a normal across it: both tangent neighbours occupied, both normal ones
    # free: beta (1 + 1 - 0 - 0).
    assert bonus[1, 3, 2] == pytest.approx(1.0)
    assert bonus[2, 3, 2] == pytest.approx(1.0)
    # On the wall, a normal along it: the wall is across the surface: beta (0 + 0 - 1 - 1).
    assert bonus[0, 3, 2] == pytest.approx(-1.0)
    assert bonus[3, 3, 2] == pytest.approx(-1.0)
    # Beside the wall, a surface parallel to it would make the wall two cells thick.
    assert bonus[1, 2, 2] == pytest.approx(-0.5)
    assert bonus[1, 4, 2] == pytest.approx(-0.5)
    # At the wall's end (column 0) the missing neighbour is unknown: beta (1/2 + 1).
    assert bonus[1, 3, 0] == pytest.approx(0.75)
    # Free all around: nothing either way; at the grid's edge the row beyond is unknown.
    assert bonus[1, 1, 2] == pytest.approx(0.0)
    assert bonus[1, 0, 2] == pytest.approx(-0.25)
    # Linear in beta; beta = 0 is no prior.
    assert np.allclose(continuity_log_prior(p, 4, 1.0), 2.0 * bonus)
    assert not continuity_log_prior(p, 4, 0.0).any()
    # A map of unknowns gives no factor.
    assert not continuity_log_prior(np.full((4, 4), 0.5), 36, 0.5).any()


def test_continuity_prior_extends_a_wall_but_not_over_its_evidence() -> None:
    # A wall along y = 2, seen at normal incidence from y = 1, with a 20 cm gap in the middle
    # where the readings came back with no echo (a doorway).
    x = np.arange(0.5, 4.51, 0.05)
    r = np.where(np.abs(x - 2.5) < 0.11, math.inf, 0.995)
    spec = GridSpec.from_bounds(0.0, 0.0, 5.0, 4.0, resolution=0.05)
    sonar = SonarModel(beam_width=math.radians(20.0), max_range=6.0, min_range=0.1)
    y, th = np.full(x.size, 1.0), np.full(x.size, math.pi / 2)
    plain = forward_map(spec, sonar, x, y, th, r, options=ForwardOptions(continuity=0.0))
    fmap = forward_map(spec, sonar, x, y, th, r)
    rows, cols = spec.to_cell(np.array([2.35, 2.5, 2.65]), np.full(3, 1.99))
    edges, centre = (rows[[0, 2]], cols[[0, 2]]), (rows[1], cols[1])
    # The wall's ends at the gap are more likely occupied with the prior than without ...
    assert np.all(fmap.occupancy()[edges] > plain.occupancy()[edges])
    # ... but the no-echo readings keep the gap open, and the wall stays one cell thick.
    assert fmap.occupancy()[centre] < 0.5
    wall_rows, wall_cols = spec.to_cell(np.arange(0.8, 2.2, 0.05), np.full(28, 1.99))
    on = fmap.occupancy()[wall_rows, wall_cols]
    assert np.all(on > 0.9)
    assert np.all(fmap.occupancy()[wall_rows - 1, wall_cols] < 0.5)  # in front: free
    assert np.all(fmap.occupancy()[wall_rows + 1, wall_cols] < on - 0.4)  # behind: hidden


def _causes_of_two_cells(options: ForwardOptions) -> tuple[float, float, float]:
    """One reading's E-step on a hand-made map: two omni cells (p = 0.9) in the same range
    bin of the cone, the echo at the nearer one's distance. Returns both cells' expected
    causes and the range noise sigma of the reading."""
    from respgrid.forward import kernels
    from respgrid.forward.model import READING_COLUMNS

    spec = GridSpec(resolution=0.05, shape=(41, 41), origin=(0.0, 0.0))
    res, k = spec.resolution, options.orientations
    sx, sy = 0.025, 1.025  # the centre of cell (20, 0); the beam along +x
    near, far = (20, 20), (23, 20)  # s = 1.0 on the axis; s = 1.0112, 8.5 degrees off it
    s_near, s_far = (math.hypot((c + 0.5) * res - sx, (r + 0.5) * res - sy) for r, c in (near, far))
    assert int(s_near / res) == int(s_far / res)  # one range bin
    p = np.full(spec.shape, 0.02)
    orient = np.zeros((k + 1, *spec.shape))
    orient[k] = 1.0  # omni: answers from every side, inside the nominal cone
    for cell in (near, far):
        p[cell] = 0.9
    answer = AnswerModel(gamma_bins=3, rho_hi=0.8, rho_lo=0.05, rho_omni=0.3, facing_bins=3)
    state = kernels.cell_state(p, orient, answer, np.full(spec.shape, -1))
    row = dict(x=sx, y=sy, theta=0.0, r=s_near, half=math.radians(10.0), rmin=0.1, rmax=3.0)
    params = np.array([[row.get(name, 0.0) for name in READING_COLUMNS]])
    acc = kernels.empty_accumulators(k, spec.shape)
    grid = np.array([spec.origin[0], spec.origin[1], res])
    kernels.e_step(params, state, grid, (answer, options.physics()), acc)
    causes = acc.causes.sum(axis=0)[k]  # the beam's own cone: what omni cells answer to
    noise = options.cell_noise * res
    sigma = math.sqrt(noise**2 + (options.sigma0 + options.sigma_rel * s_near) ** 2)
    return float(causes[near]), float(causes[far]), sigma


def test_range_likelihood_is_each_cells_own() -> None:
    # Two equally likely cells of one range bin, 1.0 and 1.0112 m from the sensor, the echo at
    # 1.0 m. Each cell's expected causes carry the range likelihood of its own distance, so
    # their ratio is exp((1.0112 - 1.0)^2 / (2 sigma^2)) (they are reached alike and answer
    # alike); the bin-centre model of the first versions gives both the same.
    options = ForwardOptions()
    assert options.range_per_cell
    assert options.cell_noise == 0.5
    near, far, sigma = _causes_of_two_cells(options)
    s_far = math.hypot(23.5 * 0.05 - 1.025, 20.5 * 0.05 - 0.025)
    assert near / far == pytest.approx(math.exp(0.5 * ((s_far - 1.0) / sigma) ** 2), rel=1e-9)
    assert near > far > 0.0
    same, also, _ = _causes_of_two_cells(ForwardOptions(range_per_cell=False, cell_noise=1.0))
    assert same == pytest.approx(also, rel=1e-12)


def test_a_third_version_file_loads_with_the_bin_centre_range_model(
    fmap: ForwardMap, tmp_path: Path
) -> None:
    # A file written before the per-cell range likelihood lacks its options: it reads as the
    # bin-centre model with a whole cell in the range noise, as it was built.
    meta, arrays = _saved_state(fmap, tmp_path)
    for key in ("range_per_cell", "cell_noise"):
        meta["options"].pop(key)
    write_forward(tmp_path / "third.npz", meta, arrays)
    third = ForwardMap.load(tmp_path / "third.npz")
    assert (third.options.range_per_cell, third.options.cell_noise) == (False, 1.0)
    expected = {**asdict(fmap.options), "range_per_cell": False, "cell_noise": 1.0}
    assert third.options == ForwardOptions(**expected)


@pytest.mark.parametrize("poses", [False, True])
def test_a_fourth_version_file_loads_with_its_pose_graph(
    fmap: ForwardMap, tmp_path: Path, poses: bool
) -> None:
    # A file of the fourth version stored whether its poses were corrected, not the pose
    # graph's version: it reads as built, the poses as stored, by the graph of version 1.
    meta, arrays = _saved_state(fmap, tmp_path)
    meta["options"].pop("pose_graph")
    meta["options"]["poses"] = poses
    write_forward(tmp_path / "fourth.npz", meta, arrays)
    fourth = ForwardMap.load(tmp_path / "fourth.npz")
    assert (fourth.options.poses, fourth.options.pose_graph) == (poses, 1)


def test_a_fourth_version_file_loads_with_independent_readings(
    fmap: ForwardMap, tmp_path: Path
) -> None:
    # A file written before the readings' redundancy and the falloff lacks their options: it
    # reads with every reading counted on its own and one answer rate, as it was built.
    meta, arrays = _saved_state(fmap, tmp_path)
    fifth = ("redundancy", "redundancy_scope", "redundancy_nominal", "answer_falloff")
    for key in (*fifth, "sweep_scale"):
        meta["options"].pop(key)
    meta["report"].pop("falloff")
    write_forward(tmp_path / "fourth.npz", meta, arrays)
    fourth = ForwardMap.load(tmp_path / "fourth.npz")
    assert fourth.options.redundancy == "independent"
    assert (fourth.options.answer_falloff, fourth.options.sweep_scale) == (False, 0.8)
    assert fourth.report.falloff == 0.0


def test_the_map_is_the_posterior_ranked_with_a_response_grid(fmap: ForwardMap) -> None:
    # The default fuses: the observed cells hold the posterior's values in a new order.
    assert fmap.report.fused == "winner-take-all n=1"
    observed = fmap.observed()
    occ, post = fmap.occupancy(), fmap.posterior()
    assert np.array_equal(np.sort(occ[observed]), np.sort(post[observed]))
    assert np.array_equal(occ[~observed], post[~observed])
    assert np.all(occ[~observed] == 0.5)
    assert fmap.report.fuse_moved == int(np.count_nonzero(occ != post))
    lines = fmap.report.lines()
    assert any(line.startswith("fused      ranked with winner-take-all") for line in lines)
    # Without fusion the map is the posterior, bit for bit.
    plain = forward_map(
        SPEC, SonarModel(max_range=5.0), *_box_log(), options=ForwardOptions(fuse="none")
    )
    assert np.array_equal(plain.occupancy(), plain.posterior())
    assert np.array_equal(plain.posterior(), post)
    assert plain.report.fused == ""
    # a file holds the posterior only where it differs from the map
    assert "posterior" in fmap.arrays()
    assert "posterior" not in plain.arrays()
    assert not any(line.startswith("fused") for line in plain.report.lines())


def test_the_posterior_round_trips(fmap: ForwardMap, tmp_path: Path) -> None:
    back = ForwardMap.load(fmap.save(tmp_path / "f.npz"))
    assert np.array_equal(back.posterior(), fmap.posterior())
    assert np.array_equal(back.occupancy(), fmap.occupancy())


def test_a_fifth_version_file_loads_unfused(fmap: ForwardMap, tmp_path: Path) -> None:
    # A file written before the rank fusion holds the EM's posterior as its map and no
    # posterior array: it reads as it was built, not fused, the posterior its map.
    meta, arrays = _saved_state(fmap, tmp_path)
    for key in ("fuse", "fuse_directions", "fuse_weight"):
        meta["options"].pop(key)
    for key in ("fused", "fuse_weight", "fuse_moved"):
        meta["report"].pop(key)
    arrays["probability"] = arrays.pop("posterior")
    write_forward(tmp_path / "fifth.npz", meta, arrays)
    fifth = ForwardMap.load(tmp_path / "fifth.npz")
    assert (fifth.options.fuse, fifth.options.fuse_weight) == ("none", 0.0)
    assert fifth.report.fused == ""
    assert np.array_equal(fifth.occupancy(), fmap.posterior())
    assert np.array_equal(fifth.posterior(), fifth.occupancy())


def test_a_posterior_of_the_wrong_shape_is_refused(fmap: ForwardMap, tmp_path: Path) -> None:
    meta, arrays = _saved_state(fmap, tmp_path)
    arrays["posterior"] = arrays["posterior"][:-1]
    write_forward(tmp_path / "bad.npz", meta, arrays)
    with pytest.raises(StateFormatError, match="array 'posterior' should have shape"):
        ForwardMap.load(tmp_path / "bad.npz")


def test_a_sixth_version_file_loads_with_the_graphs_test_choosing_the_poses(
    fmap: ForwardMap, tmp_path: Path
) -> None:
    # A file written before the forward model could choose the poses lacks the option and the
    # report's fields: it reads with the graph's test deciding, as it was built.
    meta, arrays = _saved_state(fmap, tmp_path)
    for key in ("pose_choice", "pose_penalty"):
        meta["options"].pop(key)
    fields = ("chosen_by", "test_kept", "loglik_logged", "loglik_corrected", "loglik_iteration")
    for key in fields:
        meta["report"].pop(f"pose_{key}")
    write_forward(tmp_path / "sixth.npz", meta, arrays)
    sixth = ForwardMap.load(tmp_path / "sixth.npz")
    assert (sixth.options.pose_choice, sixth.options.pose_penalty) == ("test", 0.0)
    assert sixth.report.pose_chosen_by == "test"
    assert sixth.report.lines() == ForwardMap.load(tmp_path / "new.npz").report.lines()
