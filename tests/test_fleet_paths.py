"""Fleet builds whose workers read their own inputs: folders, bag windows, lost workers."""

from __future__ import annotations

import importlib.util
import itertools
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from respgrid.errors import BagFormatError, ConfigError, LogFormatError
from respgrid.io.bagwindow import BagWindow, bag_span, read_bag_window
from respgrid.io.logs import LogOptions, read_log
from respgrid.io.rigs import BUILTIN_RIGS
from respgrid.io.rosbag import BagOptions, read_bag
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.tiles import GridRecipe
from respgrid.pipeline.build import BuildConfig, build
from respgrid.pipeline.fleet import FleetOptions, merge_tree
from respgrid.pipeline.remote import RangeTask, build_from_paths, build_range
from respgrid.pipeline.sources import (
    ReadRange,
    folder_inputs,
    group_ranges,
    list_inputs,
    plan_ranges,
)

pytest.importorskip("rosbags")
distributed = pytest.importorskip("distributed")

TF = "tf2_msgs/msg/TFMessage"
ODOM = "nav_msgs/msg/Odometry"
RANGE = "sensor_msgs/msg/Range"
CLOUD = "sensor_msgs/msg/PointCloud"
P3DX = BUILTIN_RIGS["p3dx"]


def _bags() -> ModuleType:
    """tests/io/_bags.py, the bag writers of the reader tests."""
    if "_bags" in sys.modules:
        return sys.modules["_bags"]
    spec = importlib.util.spec_from_file_location(
        "_bags", Path(__file__).parent / "io" / "_bags.py"
    )
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["_bags"] = module
    spec.loader.exec_module(module)
    return module


def cloud_bag(path: Path, kind: str, *, seconds: float = 6.0, chain: bool = False) -> Path:
    """A RosAria bag: /tf poses at 10 Hz, the p3dx's 16-sonar cloud at 10 Hz between them;
    sonar 0's values come in equal pairs (every second one a stale repeat), sonar 1 is absent
    now and then, sonar 2 hears nothing at times; ``map -> odom`` at 1 Hz if ``chain``.
    """
    b = _bags()
    ts = b.typestore(kind)
    steps = round(seconds * 10)
    messages = []
    for k in range(steps + 1):
        t = 0.1 * k
        robot = b.transform(ts, t, "odom", "base_link", 0.5 * t, 0.2 * math.sin(t), 0.1 * t)
        messages.append(("/tf", TF, t, b.tf(ts, [robot])))
        if chain and k % 10 == 0:
            corr = b.transform(ts, t, "map", "odom", 0.02 * t, 0.05, 0.01 * t)
            messages.append(("/tf", TF, t + 1e-4, b.tf(ts, [corr])))
    for k in range(steps):
        t = 0.05 + 0.1 * k
        ranges = 0.5 + 0.37 * ((np.arange(16) * 7 + k * 3) % 11)
        ranges[0] = 1.0 + 0.25 * (k // 2)
        ranges[2] = 6.0 if k % 4 == 0 else ranges[2]
        points = [
            (s.x + r * math.cos(s.yaw), s.y + r * math.sin(s.yaw))
            for s, r in zip(P3DX.sensors, ranges.tolist(), strict=True)
        ]
        if k % 5 == 4:
            points[1] = (0.0, 0.0)  # sonar 1 did not report
        messages.append(("/RosAria/sonar", CLOUD, t, b.point_cloud(ts, t, points)))
    return b.write_bag(path, kind, ts, messages)


def range_bag(path: Path, kind: str, *, seconds: float = 4.0, offset: float = 0.0) -> Path:
    """Range sonars placed by /tf_static (at the start only), odometry at 10 Hz."""
    b = _bags()
    ts = b.typestore(kind)
    static = b.tf(
        ts,
        [
            b.transform(ts, 0.0, "base_link", "sonar_front", 0.2, 0.0, 0.0),
            b.transform(ts, 0.0, "base_link", "sonar_left", 0.0, 0.1, math.pi / 2),
        ],
    )
    messages: list[Any] = [("/tf_static", TF, 0.01, static)]
    steps = round(seconds * 10)
    for k in range(steps + 1):
        t = 0.1 * k + 0.02
        messages.append(("/odom", ODOM, t, b.odometry(ts, t, offset + 0.3 * t, 1.0, 0.2 * t)))
    for k in range(steps):
        t = 0.1 * k + 0.07
        front = b.sonar_range(ts, t, "sonar_front", 1.0 + 0.1 * (k % 7))
        left = b.sonar_range(ts, t + 0.01, "sonar_left", math.inf if k % 3 else 1.5)
        messages += [("/sonar/front", RANGE, t, front), ("/sonar/left", RANGE, t + 0.01, left)]
    return b.write_bag(path, kind, ts, messages)


def _name(folder: Path, stem: str, kind: str) -> Path:
    return folder / (f"{stem}.bag" if kind == "ros1" else stem)


def _cat(logs: list[Any]) -> dict[str, np.ndarray]:
    keys = ("x", "y", "theta", "r", "t", "sensor")
    return {k: np.concatenate([getattr(log.readings, k) for log in logs]) for k in keys}


def _cuts(edges: list[float], look_back: float) -> list[BagWindow]:
    ends = [-math.inf, *edges, math.inf]
    return [BagWindow(start=a, end=b, look_back=look_back) for a, b in itertools.pairwise(ends)]


# ----------------------------------------------------------------------------- windows


@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap"])
@pytest.mark.parametrize("look_back", [0.01, 2.0])
@pytest.mark.parametrize("chain", [False, True])
def test_cloud_bag_windows_equal_the_whole_read(
    tmp_path: Path, kind: str, look_back: float, chain: bool
) -> None:
    bag = cloud_bag(_name(tmp_path, "cloud", kind), kind, chain=chain)
    opts = BagOptions(time_tolerance=0.2, map_frame="map" if chain else None)
    whole = read_bag(bag, opts)
    # 2.12 s: between the clouds at 2.05 and 2.15 s, where sonar 0 repeats its value (the
    # second a stale repeat), and between the poses at 2.1 and 2.2 s; 3.33 s: the same at
    # 3.25 / 3.35 and 3.3 / 3.4 s; 4.9 s: between two map -> odom corrections a second apart.
    parts = [read_bag_window(bag, w, opts) for w in _cuts([2.12, 3.33, 4.9], look_back)]
    got, want = _cat(parts), _cat([whole])
    for key, value in want.items():
        np.testing.assert_array_equal(got[key], value, err_msg=key)
    assert whole.path is not None
    np.testing.assert_array_equal(np.concatenate([p.path for p in parts]), whole.path)
    for name in ("readings", "no_echo", "stale_repeats", "no_pose"):
        assert sum(getattr(p.summary, name) for p in parts) == getattr(whole.summary, name)
    assert whole.summary.stale_repeats > 0
    assert parts[1].summary.start >= 2.12
    assert parts[1].summary.end < 3.33


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_range_bag_windows_with_tf_static_at_the_start(tmp_path: Path, kind: str) -> None:
    bag = range_bag(_name(tmp_path, "ranges", kind), kind)
    opts = BagOptions(time_tolerance=0.2)
    whole = read_bag(bag, opts)
    # 1.1 and 2.65 s: between two odometry poses, far from /tf_static at 0.01 s.
    parts = [read_bag_window(bag, w, opts) for w in _cuts([1.1, 2.65], 0.05)]
    got, want = _cat(parts), _cat([whole])
    for key, value in want.items():
        np.testing.assert_array_equal(got[key], value, err_msg=key)
    assert all(p.rig.sensors == whole.rig.sensors for p in parts[1:])
    span = bag_span(bag)
    assert span.start == pytest.approx(0.01)
    assert span.messages == 1 + 41 + 80  # /tf_static, odometry, ranges


def test_window_refusals(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"a bag window needs start < end \(got 2 .. 1 s\)"):
        BagWindow(start=2.0, end=1.0)
    with pytest.raises(ConfigError, match=r"look_back must be a finite time > 0 s \(got 0\)"):
        BagWindow(look_back=0.0)
    csv = tmp_path / "run.csv"
    csv.write_text("t,x,y,theta,range\n0,1,1,0,2\n")
    spec = tmp_path / "run.toml"
    spec.write_text(
        'rig = "p3dx"\n[poses]\nfile = "run.csv"\n'
        "columns = { t = 1, x = 2, y = 3, yaw = 4, range = 5 }\n"
    )
    with pytest.raises(ConfigError, match=r"run.toml: a time window is read from a bag, not"):
        read_log(spec, LogOptions(), BagWindow(start=0.0))
    with pytest.raises(BagFormatError, match=r"nothing.bag: no such bag"):
        bag_span(tmp_path / "nothing.bag")


# ----------------------------------------------------------------------------- listing


def _text_log(folder: Path, stem: str, shift: float) -> Path:
    """A log spec and its whitespace file: p3dx poses in mm and tenths of a degree."""
    rng = np.random.default_rng(int(shift * 10))
    rows = []
    for k in range(60):
        ranges = " ".join(f"{v:.0f}" for v in rng.uniform(300, 5200, 16))
        rows.append(
            f"{0.1 * k:.1f} {1000 * (shift + 0.05 * k):.0f} {2000 + 10 * k} {15 * k} {ranges}"
        )
    (folder / f"{stem}.txt").write_text("\n".join(rows) + "\n")
    spec = folder / f"{stem}.toml"
    spec.write_text(
        'rig = "p3dx"\nno_echo = 5000\n[units]\nlength = "mm"\nangle = "tenth-deg"\n'
        f'[poses]\nfile = "{stem}.txt"\n'
        "columns = { t = 1, x = 2, y = 3, yaw = 4, ranges = [5, 6, 7, 8, 9, 10, 11, 12, "
        "13, 14, 15, 16, 17, 18, 19, 20] }\n"
    )
    return spec


def _readings_csv(path: Path, seed: int) -> Path:
    rng = np.random.default_rng(seed)
    n = 400
    rows = np.column_stack(
        [
            np.arange(n) * 0.01,
            rng.uniform(0, 6, n),
            rng.uniform(0, 6, n),
            rng.uniform(-3, 3, n),
            rng.uniform(0.2, 4.5, n),
        ]
    )
    np.savetxt(path, rows, delimiter=",", header="t,x,y,theta,range", comments="", fmt="%.6f")
    return path


def _folder(folder: Path) -> Path:
    """Eleven inputs of five kinds, all in one map frame."""
    folder.mkdir()
    cloud_bag(folder / "a_cloud.bag", "ros1", seconds=8.0)
    range_bag(folder / "b_ranges.bag", "ros1", offset=1.0)
    cloud_bag(folder / "c_cloud_db3", "sqlite3", seconds=4.0)
    range_bag(folder / "d_ranges_db3", "sqlite3", offset=2.0)
    cloud_bag(folder / "e_cloud_mcap", "mcap", seconds=5.0)
    range_bag(folder / "f_ranges_mcap", "mcap", offset=3.0)
    _text_log(folder, "g_log", 0.5)
    _text_log(folder, "h_log", 2.5)
    _readings_csv(folder / "i_run.csv", 1)
    _readings_csv(folder / "j_run.csv", 2)
    range_bag(folder / "k_ranges.bag", "ros1", seconds=2.0, offset=0.5)
    (folder / "notes.md").write_text("not an input\n")
    (folder / "rig.toml").write_text('name = "spare"\n')  # a rig, no log spec
    return folder


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _folder(tmp_path_factory.mktemp("fleet") / "logs")


def test_a_folder_lists_its_inputs(inputs: Path, tmp_path: Path) -> None:
    names = [p.name for p in folder_inputs(inputs, LogOptions())]
    assert names == [
        "a_cloud.bag",
        "b_ranges.bag",
        "c_cloud_db3",
        "d_ranges_db3",
        "e_cloud_mcap",
        "f_ranges_mcap",
        "g_log.toml",
        "h_log.toml",
        "i_run.csv",
        "j_run.csv",
        "k_ranges.bag",
    ]
    bag = inputs / "c_cloud_db3"
    assert folder_inputs(bag, LogOptions()) == [bag]  # metadata.yaml: one bag
    assert list_inputs([inputs / "i_run.csv", bag]) == (inputs / "i_run.csv", bag)
    loose = tmp_path / "loose"
    loose.mkdir()
    (loose / "run.mcap").write_bytes((inputs / "e_cloud_mcap" / "e_cloud_mcap.mcap").read_bytes())
    assert folder_inputs(loose, LogOptions()) == [loose / "run.mcap"]
    with pytest.raises(BagFormatError, match=r"run.mcap: a ROS 2 .mcap file is read from its bag"):
        read_log(loose / "run.mcap")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match=r"empty: no inputs in this folder \(readings .csv"):
        folder_inputs(tmp_path / "empty", LogOptions())


def test_plans_cut_large_bags_into_windows(inputs: Path) -> None:
    listed = list_inputs([inputs])
    whole = plan_ranges(listed, LogOptions(), 4)
    assert [r.window for r in whole] == [None] * len(listed)
    cut = plan_ranges(listed, LogOptions(), 40)
    assert [r.index for r in cut] == sorted(r.index for r in cut)
    first = [r for r in cut if r.index == 0]
    assert len(first) > 1
    assert first[0].window is not None
    assert first[0].window.start == -math.inf
    assert first[-1].window is not None
    assert first[-1].window.end == math.inf
    texts = [r for r in cut if r.path.suffix in (".csv", ".toml")]
    assert all(r.window is None for r in texts)
    assert any(r.parts > 1 for r in texts)  # runs of readings by index
    assert len(cut) == 40
    assert [len(g) for g in group_ranges(whole, 4)] == [3, 3, 2, 3]
    assert group_ranges(whole, 20) == [(r,) for r in whole]
    with pytest.raises(ConfigError, match=r"shards must be >= 1 \(got 0\)"):
        plan_ranges(listed, LogOptions(), 0)


# ----------------------------------------------------------------------------- the fleet


@pytest.fixture(scope="module")
def client() -> Iterator[Any]:
    cluster = distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        scheduler_port=0,
        dashboard_address=":0",
        silence_logs=50,
    )
    with distributed.Client(cluster) as c:
        yield c
    cluster.close()


def _config(folder: Path, method: str, fleet: FleetOptions | None = None) -> BuildConfig:
    recipe = GridRecipe(resolution=0.05, method=method, tile_cells=64, hits=True)
    log = LogOptions(rig=None, time_tolerance=0.2, bag=BagOptions())
    return BuildConfig(inputs=list_inputs([folder], log), grid=recipe, log=log, fleet=fleet)


def _layers_equal(a: ResponseGrid, b: ResponseGrid, *, exact: bool) -> None:
    assert a.spec == b.spec
    for name, arr in b.layers().items():
        if exact:
            np.testing.assert_array_equal(a.layers()[name], arr, err_msg=name)
        else:
            np.testing.assert_allclose(a.layers()[name], arr, rtol=1e-5, atol=1e-4, err_msg=name)
    np.testing.assert_array_equal(a.coverage_bits(), b.coverage_bits())
    if b.has_hits:
        np.testing.assert_array_equal(a.hits(), b.hits())
    assert (a.used, a.skipped, a.clipped, a.time) == (b.used, b.skipped, b.clipped, b.time)


@pytest.mark.parametrize(
    ("method", "shards"),
    [("bayes", 40), ("dempster-shafer", 40), ("winner-take-all", 40), ("winner-take-all", 4)],
)
def test_workers_reading_a_folder_equal_the_sequential_build(
    inputs: Path, client: Any, method: str, shards: int
) -> None:
    """Bags cut into windows and text logs into runs (40 shards), or inputs grouped (4)."""
    fleet = FleetOptions(workers=2, shards=shards)
    remote = build_from_paths(_config(inputs, method, fleet), client=client, look_back=0.05)
    seq = build(_config(inputs, method))
    assert isinstance(remote.grid, ResponseGrid)
    assert isinstance(seq.grid, ResponseGrid)
    _layers_equal(remote.grid, seq.grid, exact=method == "winner-take-all")
    report = remote.fleet
    assert report is not None
    assert report.inputs == 11
    assert report.shards == shards
    assert report.readings == len(seq.inputs.readings)
    assert report.sent_bytes is not None
    assert report.sent_bytes / report.inputs < 4096  # a few kilobytes per input at most
    assert len(remote.inputs.logs) == len(seq.inputs.logs) == 9
    for mine, theirs in zip(remote.inputs.logs, seq.inputs.logs, strict=True):
        for name in ("readings", "no_echo", "stale_repeats", "no_pose", "start", "end"):
            assert getattr(mine.summary, name) == getattr(theirs.summary, name), name
        assert mine.path is not None
        np.testing.assert_array_equal(mine.path, theirs.path)
    drawn = remote.inputs.readings  # the build has readings CSVs: the picture draws readings
    np.testing.assert_array_equal(drawn.x, seq.inputs.readings.x)


def test_the_build_api_with_fleet_options_lets_the_workers_read(inputs: Path, client: Any) -> None:
    """``build()`` itself hands a fleet build to the workers: no readings are shipped."""
    fleet = FleetOptions(scheduler=client.scheduler.address, shards=16)
    said: list[str] = []
    remote = build(_config(inputs, "bayes", fleet), say=said.append)
    seq = build(_config(inputs, "bayes"))
    assert isinstance(remote.grid, ResponseGrid)
    assert isinstance(seq.grid, ResponseGrid)
    _layers_equal(remote.grid, seq.grid, exact=False)
    report = remote.fleet
    assert report is not None
    assert report.sent_bytes is not None
    assert report.sent_bytes / report.inputs < 4096
    assert any("kB to the workers: paths and ranges of 11 inputs" in line for line in said)


def test_cli_builds_a_folder_on_a_scheduler(
    inputs: Path, client: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from respgrid.cli import main

    common = ["--method", "winner-take-all", "--tile-cells", "64", "--time-tolerance", "0.2"]
    assert main(["build", str(inputs), "--out", str(tmp_path / "seq"), *common]) == 0
    seq_out = capsys.readouterr().out
    fleet = ["--scheduler", client.scheduler.address, "--shards", "16"]
    assert main(["build", str(inputs), "--out", str(tmp_path / "fleet"), *fleet, *common]) == 0
    captured = capsys.readouterr()
    assert "on 2 workers" in captured.err
    assert "kB to the workers: paths and ranges of 11 inputs" in captured.err
    line = next(t for t in seq_out.splitlines() if t.startswith("input"))
    assert line in captured.out  # the same readings and no-echo counts
    seq = ResponseGrid.load(tmp_path / "seq.npz")
    remote = ResponseGrid.load(tmp_path / "fleet.npz")
    _layers_equal(remote, seq, exact=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "fleet.npz",
        "fleet.pgm",
        "fleet.png",
        "fleet.yaml",
        "seq.npz",
        "seq.pgm",
        "seq.png",
        "seq.yaml",
    ]


def test_a_corrupt_input_stops_the_build_naming_it(
    inputs: Path, client: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from respgrid.cli import main

    folder = tmp_path / "logs"
    folder.mkdir()
    for name in ("i_run.csv", "j_run.csv"):
        (folder / name).write_bytes((inputs / name).read_bytes())
    bad = folder / "k_bad.csv"
    bad.write_text("t,x,y,theta,range\n0,1,1,0,2\n1,1,oops,0,2\n")
    out = tmp_path / "map"
    assert (
        main(["build", str(folder), "--out", str(out), "--scheduler", client.scheduler.address])
        == 1
    )
    err = capsys.readouterr().err
    assert f"error: {bad}:3: column" in err
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == [folder]  # nothing written
    with pytest.raises(LogFormatError, match=r"k_bad.csv:3: column"):
        build_range(
            RangeTask(
                ranges=(ReadRange(index=0, path=bad),),
                log=LogOptions(),
                recipe=GridRecipe(resolution=0.05),
                margin=0.5,
                points=False,
            )
        )


@pytest.mark.parametrize("shards", [1, 8])
def test_an_input_without_readings_is_refused(tmp_path: Path, client: Any, shards: int) -> None:
    bag = range_bag(tmp_path / "ranges.bag", "ros1")
    log = LogOptions(time_tolerance=0.0)  # no reading has a pose at its stamp
    config = BuildConfig(
        inputs=(bag,),
        grid=GridRecipe(resolution=0.05),
        log=log,
        fleet=FleetOptions(workers=2, shards=shards),
    )
    assert len(plan_ranges((bag,), log, shards)) == shards  # whole, or in windows
    with pytest.raises(ConfigError, match=r"ranges.bag: no readings to map"):
        build_from_paths(config, client=client)
    with pytest.raises(ConfigError, match=r"needs fleet options \(--workers or --scheduler\)"):
        build_from_paths(BuildConfig(inputs=(bag,), grid=GridRecipe(resolution=0.05)))
    nothing = BuildConfig(inputs=(), grid=GridRecipe(resolution=0.05), fleet=config.fleet)
    with pytest.raises(ConfigError, match=r"a build needs at least one input"):
        build_from_paths(nothing, client=client)
    with pytest.raises(ConfigError, match=r"a merge tree needs at least one partial state"):
        merge_tree(client, [])


def test_a_lost_worker_changes_nothing(inputs: Path) -> None:
    """SIGKILL one of two workers mid-build: Dask reruns its tasks, the map is the same."""
    cluster = distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        scheduler_port=0,
        dashboard_address=":0",
        silence_logs=50,
    )
    try:
        with distributed.Client(cluster) as c:
            config = _config(inputs, "bayes", FleetOptions(workers=2, shards=40))
            calm = build_from_paths(config, client=c, look_back=0.05)
            pids = c.run(os.getpid)
            result: dict[str, Any] = {}

            def run() -> None:
                result["build"] = build_from_paths(config, client=c, look_back=0.05)

            worker = threading.Thread(target=run)
            worker.start()
            victim = None
            while victim is None and worker.is_alive():
                busy = [w for w, keys in c.processing().items() if keys and w in pids]
                victim = busy[0] if busy else None
                time.sleep(0.002)
            assert victim is not None, "the build ended before a worker could be killed"
            os.kill(pids[victim], signal.SIGKILL)
            worker.join(timeout=120)
            assert not worker.is_alive()
            assert victim not in c.run(os.getpid)  # a new worker took its place
    finally:
        cluster.close()
    lost = result["build"]
    assert isinstance(lost.grid, ResponseGrid)
    assert isinstance(calm.grid, ResponseGrid)
    _layers_equal(lost.grid, calm.grid, exact=True)  # Bayes too: the merge tree is fixed
