"""Bit-identity harness: every state array of a fixed set of builds, before and after a change.

Run each side from its own checkout, each with a fresh numba cache (the cache is keyed per
source file: a moved constant can leave old machine code running)::

    NUMBA_CACHE_DIR=$(mktemp -d) PYTHONPATH=src python benchmarks/identity.py capture before.npz
    # ... change the code (or check out the other branch) ...
    NUMBA_CACHE_DIR=$(mktemp -d) PYTHONPATH=src python benchmarks/identity.py capture after.npz
    python benchmarks/identity.py compare before.npz after.npz

``compare`` prints one line per key (equal or not, the largest absolute difference and the
number of differing elements) and a summary, and exits 1 on any difference or missing key.
Equality is bitwise: float32 compared as uint32, float64 as uint64 (so -0.0 against 0.0, NaN
payloads and one-ulp changes all count).

What is captured (the scenarios of issue 13), through the public API and the CLI only, so
that the same script runs on the code before and after a redesign:

- ``study/``: the runs of ``respgrid demo --seeds 2 --worlds all`` (every bundled world,
  seeds 0 and 1, echo margins 55, 31 and 44 dB) and, per run, the demo's map variants (55 dB:
  every method with n in 1..32, the classic grid and the alpha variants; 31 and 44 dB: every
  method with n = 1 and 8 and the classic grid), simulated by the study's ``make_run`` and
  built as its ``build_map`` builds them (checked against ``build_map`` once a run);
- ``udacity/``: ``respgrid build`` of the Udacity RoboND log with
  ``docs/examples/udacity-robond-8sonar.toml``, unbounded, every method;
- ``rosaria/``: ``respgrid build`` of a RosAria bag (a P3-DX in a box room, written with the
  test helpers of ``tests/io/_bags.py``), unbounded, every method;
- ``forgetting/``: ``half_life = 5 s`` on the paper-lab run (seed 0), every method, by
  ``update_many`` and by per-reading ``update``, read at the last reading and 4 s later;
- ``merge/``: ``respgrid.merge`` of the maps of the first and second half of that run;
- ``stream/``: per-reading ``ResponseGrid.update`` and ``TiledGrid.update`` of that run;
- ``tiled/``: ``TiledGrid.update_many`` of that run, every tile.

Per grid: the stored state (``state_arrays()``: the method's layers, ``coverage_bits``,
``hits``, ``t_last``), ``layers()``, ``occupancy()``, ``responses()``, ``coverage()``,
``hits()``, the counts (used, skipped, clipped) and the time; for the study's maps the state,
occupancy, coverage, counts and time only; per CLI build also every array of the written
state file and the pixels of the PNG.

Arrays up to ``--store-mb`` (default 16 MB) are stored in full, except the study's maps of
the office world (438,600 cells, hundreds of MB a run), which are kept by SHA-256, sum, min
and max only: ``compare`` still tells equal from not for them, but shows the sums and maxima
instead of the largest element difference. ``--store-mb 0`` stores digests only.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import math
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterable
from contextlib import redirect_stdout
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

import respgrid
from respgrid import GridSpec, ResponseGrid, TiledGrid
from respgrid.cli import main as cli_main
from respgrid.experiments.study import Variant, build_map, classic_sonar, make_run

REPO = Path(__file__).resolve().parents[1]
UDACITY = Path("/work/shared/datasets/udacity-robond-8sonar")
UDACITY_SPEC = REPO / "docs" / "examples" / "udacity-robond-8sonar.toml"
METHODS = ("bayes", "dempster-shafer", "winner-take-all")
# As respgrid.experiments.demo runs them with --worlds all, restated so a change there does
# not silently change what is captured.
WORLDS = ("mirror-hallway", "office", "paper-lab")
SEEDS = (0, 1)
MARGINS_DB = (55.0, 31.0, 44.0)
CURVE_N = (1, 2, 4, 6, 8, 12, 16, 24, 32)
ALPHAS: tuple[float | str, ...] = ("per-cell", 0.5, 1.0, 2.0, 5.0)
HALF_LIFE = 5.0
MANIFEST = "__manifest__"

Array = NDArray[Any]


def study_variants(margin_db: float) -> list[Variant]:
    """The demo's map variants of one run (``run_demo`` with ``extended``)."""
    if margin_db != 55.0:
        out = [Variant(method=m, directions=n) for m in METHODS for n in (1, 8)]
        return [*out, Variant(method="classic", directions=1)]
    out = [Variant(method=m, directions=n) for m in METHODS for n in CURVE_N]
    out.append(Variant(method="classic", directions=1))
    out += [
        Variant(method=m, directions=8, alpha=a)
        for m in ("bayes", "dempster-shafer")
        for a in ALPHAS
    ]
    return out


def digest(a: Array) -> str:
    """SHA-256 over an array's dtype, shape and bytes."""
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str}|{a.shape}|".encode())
    h.update(a.tobytes())
    return h.hexdigest()


class Capture:
    """Arrays by key: every one digested, those up to ``limit`` bytes kept in full."""

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self.store = True  # False: digests only (the office world's study maps)
        self.arrays: dict[str, Array] = {}
        self.manifest: dict[str, dict[str, Any]] = {}

    def add(self, key: str, value: Any, *, store: bool = True) -> None:
        """Digest ``value`` under ``key``; keep it in full if ``store`` and within the limit."""
        if key in self.manifest:
            raise ValueError(f"duplicate key {key!r}")
        a = np.ascontiguousarray(np.asarray(value))
        entry: dict[str, Any] = {"dtype": a.dtype.str, "shape": list(a.shape), "sha256": digest(a)}
        if a.dtype.kind in "biuf" and a.size:
            finite = a[np.isfinite(a)] if a.dtype.kind == "f" else a
            entry["sum"] = float(finite.sum(dtype=np.float64)) if finite.size else 0.0
            entry["min"] = float(finite.min()) if finite.size else None
            entry["max"] = float(finite.max()) if finite.size else None
            entry["nonfinite"] = int(a.size - finite.size)
        entry["stored"] = store and a.nbytes <= self.limit
        if entry["stored"]:
            self.arrays[key] = a.copy()
        self.manifest[key] = entry

    def grid(self, prefix: str, grid: ResponseGrid, *, light: bool = False) -> None:
        """A fixed grid's state, derived values, counts and time.

        ``light`` (the study's hundreds of maps): no ``layers()`` and no ``responses()``
        (derived from the stored state; the other scenarios capture them for every method).
        """
        for name, value in grid.state_arrays().items():
            self.add(f"{prefix}/state/{name}", value, store=self.store)
        if not light:
            for name, value in grid.layers().items():
                self.add(f"{prefix}/layers/{name}", value, store=self.store)
        self.add(f"{prefix}/occupancy", grid.occupancy(), store=self.store)
        if not light:
            self.add(f"{prefix}/responses", grid.responses(), store=self.store)
        if grid.has_coverage:
            self.add(f"{prefix}/coverage", grid.coverage(), store=self.store)
        if grid.has_hits:
            self.add(f"{prefix}/hits", grid.hits(), store=self.store)
        self.add(f"{prefix}/counts", np.array([grid.used, grid.skipped, grid.clipped], np.int64))
        self.add(f"{prefix}/time", np.array([math.nan if grid.time is None else grid.time]))

    def tiled(self, prefix: str, grid: TiledGrid) -> None:
        """Every tile of a tiled grid, and the grid over its explored extent."""
        for (ti, tj), tile in sorted(grid.tiles.items()):
            self.grid(f"{prefix}/tile_{ti}_{tj}", tile)
        spec = grid.extent()
        self.add(f"{prefix}/extent", np.array([*spec.origin, spec.resolution, *spec.shape]))
        self.add(f"{prefix}/occupancy", grid.occupancy())
        if grid.has_coverage:
            self.add(f"{prefix}/coverage", grid.coverage())
        self.add(f"{prefix}/counts", np.array([grid.used, grid.skipped, grid.clipped], np.int64))
        self.add(f"{prefix}/time", np.array([math.nan if grid.time is None else grid.time]))

    def state_file(self, prefix: str, path: Path) -> None:
        """Every array of a state file as written, its counts, and the grid it loads as."""
        with np.load(path) as archive:
            meta = json.loads(archive["__meta__"].tobytes().decode("utf-8"))
            for name in sorted(archive.files):
                if name != "__meta__":
                    self.add(f"{prefix}/file/{name}", archive[name])
        counts = meta["counts"]
        self.add(f"{prefix}/file/counts", np.array([counts[k] for k in sorted(counts)], np.int64))
        # The loaded grid's state is the file's arrays again: only what it derives from them.
        loaded = (TiledGrid if meta.get("kind") == "tiled" else ResponseGrid).load(path)
        self.add(f"{prefix}/loaded/occupancy", loaded.occupancy())
        if loaded.has_coverage:
            self.add(f"{prefix}/loaded/coverage", loaded.coverage())
        if isinstance(loaded, ResponseGrid):
            self.add(f"{prefix}/loaded/responses", loaded.responses())

    def image(self, key: str, path: Path) -> None:
        from PIL import Image

        with Image.open(path) as img:
            self.add(key, np.asarray(img))

    def write(self, path: Path) -> None:
        meta = {
            "respgrid_version": respgrid.__version__,
            "limit": self.limit,
            "keys": self.manifest,
        }
        blob = np.frombuffer(json.dumps(meta, sort_keys=True).encode("utf-8"), dtype=np.uint8)
        with path.open("wb") as handle:
            np.savez_compressed(handle, **{MANIFEST: blob}, **self.arrays)  # type: ignore[arg-type]


def readings_of(run: Any) -> tuple[Array, Array, Array, Array, Array]:
    rd = run.sim.readings
    return rd.x, rd.y, rd.theta, rd.r, rd.t


def study_map(variant: Variant, run: Any) -> ResponseGrid:
    """``build_map(variant, run)``'s grid, built once (``build_map`` builds three times to time)."""
    sensor = run.sim.rig.sensors[0]
    if variant.method == "classic":
        sonar, method, n = classic_sonar(sensor.beam_width), "bayes", 1
    else:
        sonar = respgrid.SonarModel(
            beam_width=sensor.beam_width,
            max_range=min(10.0, sensor.max_range),
            min_range=sensor.min_range,
            alpha=variant.alpha,
        )
        method, n = variant.method, variant.directions
    grid = ResponseGrid(run.truth.spec, sonar, method=method, directions=n, coverage=True)
    x, y, theta, r, t = readings_of(run)
    grid.update_many(x, y, theta, r, t=t)
    return grid


def capture_study(cap: Capture, log: Callable[[str], None]) -> None:
    """The study's runs and maps.

    The first map of each run is also built by the study's ``build_map``, and must equal
    :func:`study_map`'s, so that the faster single build is known to be the study's map.
    """
    for world in WORLDS:
        for seed in SEEDS:
            for margin in MARGINS_DB:
                run = make_run(world, seed, margin_db=margin)
                prefix = f"study/{world}/seed{seed}/margin{margin:g}"
                cap.store = world != "office"  # 438,600 cells: hundreds of MB a run
                x, y, theta, r, t = readings_of(run)
                for name, value in (("x", x), ("y", y), ("theta", theta), ("r", r), ("t", t)):
                    cap.add(f"{prefix}/readings/{name}", value)
                for k, variant in enumerate(study_variants(margin)):
                    grid = study_map(variant, run)
                    if k == 0:
                        official, _ = build_map(variant, run)
                        for name, value in official.state_arrays().items():
                            if digest(value) != digest(grid.state_arrays()[name]):
                                raise SystemExit(f"{prefix}: build_map differs in {name}")
                    cap.grid(f"{prefix}/{variant.label.replace(' ', '_')}", grid, light=True)
                    del grid
                cap.store = True
                log(f"study {world} seed {seed} margin {margin:g} dB")


def _cli(args: list[str]) -> None:
    out = io.StringIO()
    with redirect_stdout(out):
        code = cli_main(args)
    if code != 0:
        raise SystemExit(f"respgrid {' '.join(args)} failed ({code}):\n{out.getvalue()}")


def capture_udacity(cap: Capture, tmp: Path, data: Path) -> None:
    folder = tmp / "udacity"
    folder.mkdir()
    for name in ("poses.txt", "measurement.txt"):
        (folder / name).symlink_to(data / name)
    spec = folder / UDACITY_SPEC.name
    shutil.copyfile(UDACITY_SPEC, spec)
    for method in METHODS:
        prefix = folder / f"map-{method}"
        _cli(["build", str(spec), "--out", str(prefix), "--method", method])
        cap.state_file(f"udacity/{method}", prefix.with_suffix(".npz"))
        cap.image(f"udacity/{method}/png", prefix.with_suffix(".png"))


def _box_range(x: float, y: float, yaw: float, box: tuple[float, float, float, float]) -> float:
    """Distance from ``(x, y)`` inside ``box`` (xmin, ymin, xmax, ymax) to a wall along ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    hits = []
    if c > 1e-12:
        hits.append((box[2] - x) / c)
    if c < -1e-12:
        hits.append((box[0] - x) / c)
    if s > 1e-12:
        hits.append((box[3] - y) / s)
    if s < -1e-12:
        hits.append((box[1] - y) / s)
    return min(hits)


def write_rosaria_bag(path: Path) -> Path:
    """A RosAria log: /tf odom -> base_link at 10 Hz, /RosAria/sonar clouds of a P3-DX ring."""
    sys.path.insert(0, str(REPO / "tests" / "io"))
    from _bags import point_cloud, tf, transform, typestore, write_bag

    from respgrid.io.rigs import load_rig

    rig = load_rig("p3dx")
    ts = typestore("ros1")
    box = (-1.0, -1.7, 5.0, 2.1)
    messages = []
    for k in range(160):
        t = 0.1 * k
        px, py, yaw = 0.025 * k, 0.3 * math.sin(0.05 * k), 0.4 * math.sin(0.03 * k)
        messages.append(
            (
                "/tf",
                "tf2_msgs/msg/TFMessage",
                t,
                tf(ts, [transform(ts, t, "odom", "base_link", px, py, yaw)]),
            )
        )
        points = []
        for i, mount in enumerate(rig.sensors):
            c, s = math.cos(yaw), math.sin(yaw)
            mx, my = px + c * mount.x - s * mount.y, py + s * mount.x + c * mount.y
            r = min(_box_range(mx, my, yaw + mount.yaw, box), 5.0) + 0.003 * ((7 * k + i) % 5)
            points.append((mount.x + r * math.cos(mount.yaw), mount.y + r * math.sin(mount.yaw)))
        cloud_t = t + 0.05
        messages.append(
            (
                "/RosAria/sonar",
                "sensor_msgs/msg/PointCloud",
                cloud_t,
                point_cloud(ts, cloud_t, points),
            )
        )
    return write_bag(path, "ros1", ts, messages)


def capture_rosaria(cap: Capture, tmp: Path) -> None:
    bag = write_rosaria_bag(tmp / "rosaria.bag")
    for method in METHODS:
        prefix = tmp / f"rosaria-{method}"
        _cli(["build", str(bag), "--out", str(prefix), "--method", method])
        cap.state_file(f"rosaria/{method}", prefix.with_suffix(".npz"))
        cap.image(f"rosaria/{method}/png", prefix.with_suffix(".png"))


def capture_paper_lab(cap: Capture, run: Any) -> None:
    """Forgetting, merge of two halves, streaming updates and a tiled build of one run."""
    spec: GridSpec = run.truth.spec
    sonar = respgrid.SonarModel(
        beam_width=run.sim.rig.sensors[0].beam_width,
        max_range=min(10.0, run.sim.rig.sensors[0].max_range),
        min_range=run.sim.rig.sensors[0].min_range,
    )
    x, y, theta, r, t = readings_of(run)
    half = len(x) // 2
    for method in METHODS:

        def fresh(**options: Any) -> ResponseGrid:
            return ResponseGrid(spec, sonar, method, 8, hits=True, **options)  # noqa: B023

        grid = fresh(half_life=HALF_LIFE)
        grid.update_many(x, y, theta, r, t=t)
        cap.grid(f"forgetting/{method}/batch", grid)
        streamed = fresh(half_life=HALF_LIFE)
        for i in range(len(x)):
            streamed.update(float(x[i]), float(y[i]), float(theta[i]), float(r[i]), t=float(t[i]))
        cap.grid(f"forgetting/{method}/stream", streamed)
        for name, g in (("batch", grid), ("stream", streamed)):
            g.advance_time(float(t[-1]) + 4.0)
            cap.grid(f"forgetting/{method}/{name}+4s", g)

        first, second = fresh(), fresh()
        first.update_many(x[:half], y[:half], theta[:half], r[:half], t=t[:half])
        second.update_many(x[half:], y[half:], theta[half:], r[half:], t=t[half:])
        cap.grid(f"merge/{method}/first", first)
        cap.grid(f"merge/{method}/second", second)
        cap.grid(f"merge/{method}/merged", respgrid.merge(first, second))

        stream = fresh()
        for i in range(len(x)):
            stream.update(float(x[i]), float(y[i]), float(theta[i]), float(r[i]), t=float(t[i]))
        cap.grid(f"stream/{method}/fixed", stream)
        tiled = TiledGrid(spec.resolution, sonar, method, 8, tile_cells=64, hits=True)
        for i in range(len(x)):
            tiled.update(float(x[i]), float(y[i]), float(theta[i]), float(r[i]), t=float(t[i]))
        cap.tiled(f"stream/{method}/tiled", tiled)

        batch = TiledGrid(spec.resolution, sonar, method, 8, tile_cells=64, hits=True)
        batch.update_many(x, y, theta, r, t=t)
        cap.tiled(f"tiled/{method}", batch)


SCENARIOS = ("study", "udacity", "rosaria", "lab")


def capture(out: Path, limit_mb: float, udacity: Path, scenarios: set[str]) -> int:
    if out.exists():
        print(f"error: {out} exists", file=sys.stderr)
        return 1
    unknown = scenarios - set(SCENARIOS)
    if unknown:
        print(f"error: unknown scenarios {sorted(unknown)}; valid: {SCENARIOS}", file=sys.stderr)
        return 1
    if "udacity" in scenarios and not (udacity / "poses.txt").is_file():
        print(f"error: no Udacity data in {udacity} (--udacity DIR)", file=sys.stderr)
        return 1
    start = time.perf_counter()

    def log(what: str) -> None:
        print(f"{time.perf_counter() - start:7.1f} s  {what}", file=sys.stderr)

    cap = Capture(int(limit_mb * 1e6))
    if "study" in scenarios:
        capture_study(cap, log)
    with tempfile.TemporaryDirectory(prefix="respgrid-identity-") as name:
        tmp = Path(name)
        if "udacity" in scenarios:
            capture_udacity(cap, tmp, udacity)
            log("udacity")
        if "rosaria" in scenarios:
            capture_rosaria(cap, tmp)
            log("rosaria")
    if "lab" in scenarios:
        capture_paper_lab(cap, make_run("paper-lab", 0))
        log("forgetting, merge, stream, tiled (lab)")
    cap.write(out)
    stored = sum(e["stored"] for e in cap.manifest.values())
    log(
        f"wrote {out}: {len(cap.manifest)} keys ({stored} stored in full), "
        f"{out.stat().st_size / 1e6:.1f} MB"
    )
    return 0


def _load(path: Path) -> tuple[dict[str, Any], Any]:
    archive = np.load(path)
    meta = json.loads(archive[MANIFEST].tobytes().decode("utf-8"))
    return meta, archive


def _as_bits(a: Array) -> Array:
    if a.dtype.kind == "f":
        return a.view(np.dtype(f"u{a.dtype.itemsize}"))
    return a


def compare_arrays(a: Array, b: Array) -> tuple[bool, float, int]:
    """``(equal, max abs diff, differing elements)``, bitwise (floats by their bits)."""
    differ = _as_bits(a) != _as_bits(b)
    count = int(np.count_nonzero(differ))
    if not count:
        return True, 0.0, 0
    fa, fb = a[differ].astype(np.float64), b[differ].astype(np.float64)
    with np.errstate(invalid="ignore"):
        gap = np.abs(fa - fb)
    same_nonfinite = (fa == fb) | (np.isnan(fa) & np.isnan(fb))
    gap = np.where(same_nonfinite, 0.0, np.where(np.isnan(gap), np.inf, gap))
    return False, float(gap.max()), count


def compare(path_a: Path, path_b: Path, only_different: bool) -> int:
    meta_a, arch_a = _load(path_a)
    meta_b, arch_b = _load(path_b)
    print(f"A: {path_a} (respgrid {meta_a['respgrid_version']})")
    print(f"B: {path_b} (respgrid {meta_b['respgrid_version']})")
    keys_a, keys_b = meta_a["keys"], meta_b["keys"]
    bad = 0
    for key in sorted(set(keys_a) | set(keys_b)):
        ea, eb = keys_a.get(key), keys_b.get(key)
        if ea is None or eb is None:
            line, ok = f"DIFFERENT: only in {'B' if ea is None else 'A'}", False
        elif (ea["dtype"], ea["shape"]) != (eb["dtype"], eb["shape"]):
            line, ok = (
                f"DIFFERENT: {ea['dtype']} {ea['shape']} vs {eb['dtype']} {eb['shape']}",
                False,
            )
        elif ea["stored"] and eb["stored"]:
            ok, gap, count = compare_arrays(arch_a[key], arch_b[key])
            total = int(np.prod(ea["shape"], dtype=np.int64))
            line = "equal" if ok else f"DIFFERENT max_abs_diff={gap:.6g} differing={count}/{total}"
        else:
            ok = ea["sha256"] == eb["sha256"]
            line = (
                "equal (sha256)"
                if ok
                else (
                    f"DIFFERENT (sha256; not stored) sum {ea.get('sum')!r} vs {eb.get('sum')!r}, "
                    f"max {ea.get('max')!r} vs {eb.get('max')!r}"
                )
            )
        bad += not ok
        if not ok or not only_different:
            print(f"{key}: {line}")
    total = len(set(keys_a) | set(keys_b))
    print(f"{total} keys: {total - bad} equal, {bad} different")
    return 1 if bad else 0


def main(argv: Iterable[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    cap = sub.add_parser("capture", help="build every scenario and write OUT.npz")
    cap.add_argument("out", type=Path)
    cap.add_argument(
        "--store-mb",
        type=float,
        default=16.0,
        help="arrays up to this size are stored in full (default 16)",
    )
    cap.add_argument("--udacity", type=Path, default=UDACITY, help="the Udacity data folder")
    cap.add_argument(
        "--scenarios",
        default=",".join(SCENARIOS),
        help=f"comma-separated subset of {','.join(SCENARIOS)} (default all; "
        "captures of different subsets do not compare equal)",
    )
    cmp = sub.add_parser("compare", help="compare two captures; exit 1 on any difference")
    cmp.add_argument("a", type=Path)
    cmp.add_argument("b", type=Path)
    cmp.add_argument("--only-different", action="store_true", help="print differing keys only")
    args = parser.parse_args(None if argv is None else list(argv))
    if args.command == "capture":
        scenarios = {s.strip() for s in args.scenarios.split(",")}
        return capture(args.out, args.store_mb, args.udacity, scenarios)
    return compare(args.a, args.b, args.only_different)


if __name__ == "__main__":
    raise SystemExit(main())
