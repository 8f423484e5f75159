"""The other subcommands: export, merge, figures, rig show, demo, simulate, world show."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from respgrid.cli.options import check_bag_folder, check_file, check_folder, check_prefix
from respgrid.core.atomic import check_place, check_writable
from respgrid.core.outputs import OutputSet
from respgrid.core.progress import Progress
from respgrid.core.text import printable
from respgrid.errors import ConfigError
from respgrid.mapping.mapper import ResponseGrid
from respgrid.viz import pyplot


def _check_outputs(paths: list[Path], *, overwrite: bool, folder: bool = False) -> None:
    """Refuse, before any work, outputs that exist (unless ``overwrite``) or cannot be made."""
    for path in paths:
        check_writable(path, overwrite=overwrite, folder=folder)
        check_place(path)


def _refuse_forward(path: str, what: str, why: str) -> None:
    """A clear error when ``path`` holds a forward map, which ``what`` does not take."""
    from respgrid.store.state import FORWARD_KIND, KIND_KEY, read_state

    meta, _ = read_state(path)
    if meta.get(KIND_KEY) == FORWARD_KIND:
        raise ConfigError(f"{path}: {what} does not apply to a forward map: {why}")


def cmd_export(args: argparse.Namespace) -> int:
    """``respgrid export STATE.npz --format map-server|png|rosbag|diagnostics --out PREFIX``."""
    from respgrid.io.export import ExportOptions, export_grid, export_outputs, load_any

    if args.format == "rosbag":
        check_bag_folder(args.out)
        args.out = args.out.rstrip("/") or args.out
    else:
        check_prefix(args.out, writes="PREFIX.yaml, PREFIX.pgm, ...")
    if args.format == "diagnostics":
        from respgrid.viz.diagnostics import diagnostic_outputs, write_diagnostic_pngs

        why = "its layers are a response grid's; export the forward map as png"
        _refuse_forward(args.state, "export --format diagnostics", why)
        grid = ResponseGrid.load(args.state)
        _check_outputs(diagnostic_outputs(grid, args.out), overwrite=args.overwrite)
        with OutputSet():
            written = write_diagnostic_pngs(
                grid, args.out, pool=args.pool, overwrite=args.overwrite
            )
        for path in written:
            print(f"wrote      {path}")
        return 0

    options = ExportOptions(
        occupied=args.occupied_thresh,
        free=args.free_thresh,
        coverage=args.coverage,
        mode=args.mode,
        storage=args.storage,
        overwrite=args.overwrite,
    )
    _check_outputs(
        export_outputs(args.format, args.out, args.mode),
        overwrite=args.overwrite,
        folder=args.format == "rosbag",
    )
    state = load_any(args.state)  # a response grid or a forward map
    with OutputSet():
        written = export_grid(state, args.format, args.out, options)
    for path in written:
        print(f"wrote      {path}")
    return 0


def cmd_merge(args: argparse.Namespace) -> int:
    """``respgrid merge A.npz B.npz ... --out M.npz``: one map from maps of the same method, n
    and sensor model (Bayes: log-odds added, minus the prior k - 1 times; Dempster-Shafer:
    weights added; winner-take-all: maximum). ``--transform X,Y,YAW_DEG`` once per input
    places each map's frame in the first's (0,0,0 for none)."""
    from respgrid.io.sanity import duplicate_maps
    from respgrid.mapping.merge import Transform2D, is_exact, merge

    check_prefix(args.out, writes="PREFIX.npz")
    out = Path(args.out if args.out.endswith(".npz") else args.out + ".npz")
    if out.name != Path(args.out).name:
        print(
            f"note: --out {args.out}: writing {out} (.npz appended, as build does)", file=sys.stderr
        )
    _check_outputs([out], overwrite=args.overwrite)
    for path in args.states:
        why = (
            "a forward map explains one whole log; build one map from all the logs instead "
            "(respgrid build A B ... --method forward)"
        )
        _refuse_forward(path, "merge", why)
    grids = [ResponseGrid.load(path) for path in args.states]
    transforms = None
    if args.transform:
        if len(args.transform) != len(grids):
            raise ConfigError(
                f"--transform: got {len(args.transform)} for {len(grids)} maps "
                "(give one per map, 0,0,0 for a map already in the first's frame)"
            )
        transforms = [Transform2D.from_degrees(*t) for t in args.transform]
    duplicate_maps(grids, args.states, allow=args.allow_duplicates)
    merged = merge(*grids, transforms=transforms)
    with OutputSet():
        merged.save(out, overwrite=args.overwrite)
    spec = merged.spec
    for i, (path, grid) in enumerate(zip(args.states, grids, strict=True)):
        note = ""
        if transforms is not None and not transforms[i].is_identity:
            exact = is_exact(grid.spec, grid.directions, transforms[i], spec)
            note = "  (exact)" if exact else "  (resampled: nearest cell and bin)"
        print(
            f"input      {path}: {grid.spec.rows} x {grid.spec.cols} cells, {grid.used} readings"
            f"{note}"
        )
    print(
        f"merged     {merged.method.value}, n = {merged.directions}, {spec.rows} x {spec.cols} "
        f"cells of {spec.resolution} m, {merged.used} readings"
    )
    print(f"wrote      {out}")
    return 0


def cmd_figures(args: argparse.Namespace) -> int:
    """``respgrid figures NAME --out DIR``: reproduce a figure of docs/beyond-the-paper.md
    (diagnostics, forgetting, headline, transforms or all); writes DIR/NAME.png and .json.
    ``corridor --log LOG`` measures every paper configuration's map of a real corridor log
    (and the forward map's) against the log's echoes; ``all`` includes it when given --log."""
    import json

    from respgrid.experiments.beyond import FIGURES, LOG_FIGURES, corridor_table, run_figure

    log = getattr(args, "log", None)
    if args.name == "all":
        names = FIGURES + (LOG_FIGURES if log is not None else ())
    else:
        names = (args.name,)
    check_folder(args.out)
    check_place(Path(args.out) / f"{names[0]}.png")
    pyplot()  # fail before any work when the pictures cannot be drawn
    with OutputSet():
        lines = []
        for name in names:
            numbers = run_figure(name, args.out, seed=args.seed, overwrite=args.overwrite, log=log)
            if name in LOG_FIGURES:
                lines.append(
                    f"{name}: {numbers['log']}, {numbers['readings']} readings, "
                    f"{numbers['resolution'] * 100:g} cm cells, {len(numbers['walls'])} walls"
                )
                lines.extend(corridor_table(numbers))
                continue
            lines.append(f"{name}: {json.dumps(_headline_numbers(name, numbers))}")
    print("\n".join(lines))
    print(f"wrote      {Path(args.out)}/")
    return 0


def _headline_numbers(name: str, numbers: dict[str, object]) -> object:
    """The few numbers of a reproduction worth printing (the JSON file has them all)."""
    if name == "forgetting":
        runs = numbers["runs"]
        assert isinstance(runs, dict)
        keys = ("box_leaves_after_s", "box_cells_at_end", "static_vs_no_forgetting")
        return {
            method: {h: {k: run[k] for k in keys} for h, run in per_method.items()}
            for method, per_method in runs.items()
        }
    if name == "transforms":
        rows = numbers["transforms"]
        assert isinstance(rows, list)
        return [
            [r["x"], r["y"], r["yaw_deg"], r["mean_abs_dp"], r["occupied_disagree_1cell"]]
            for r in rows
        ]
    return {k: v for k, v in numbers.items() if k not in ("cells",)}


def cmd_rig_show(args: argparse.Namespace) -> int:
    """``respgrid rig show RIG --out rig.png``: draw a rig seen from above."""
    from respgrid.io.rigs import load_rig
    from respgrid.viz.rigs import draw_rig

    check_file(args.out, "rig.png")
    rig = load_rig(args.rig)
    path = draw_rig(rig, args.out, overwrite=args.overwrite)
    for i, s in enumerate(rig.sensors):
        yaw = math.degrees(s.yaw)
        print(
            f"{i:3d} {printable(s.name):>12}  x {s.x:+.3f} m  y {s.y:+.3f} m  yaw {yaw:+7.1f} deg"
            f"  beam {math.degrees(s.beam_width):g} deg  {s.min_range:g}..{s.max_range:g} m"
            + (f"  rotating, {s.steps} steps" if s.rotating else "")
        )
    print(f"wrote      {path}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """``respgrid demo``: simulate the paper's experiment and reproduce its Figure 2."""
    from respgrid.experiments.demo import DemoConfig, run_demo

    check_folder(args.out)
    config = DemoConfig(
        out_dir=Path(args.out),
        seeds=args.seeds,
        worlds=tuple(args.worlds.split(",")),
        forward=getattr(args, "forward", None),
    )
    check_place(config.out_dir / "report.md")
    with OutputSet():
        run_demo(config)
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    """``respgrid simulate WORLD --out DIR``: simulate sonar readings and their ground truth.

    Writes DIR/readings.csv (for ``respgrid build``), DIR/truth.npz, DIR/truth.png and
    DIR/summary.json, and prints the readings per cause.
    """
    from respgrid.sim import EchoModel, OdometryModel, Trajectory, load_world, simulate
    from respgrid.sim.output import RUN_FILES, check_run_outputs, format_summary, write_run
    from respgrid.sim.truth import default_spec

    check_folder(args.out)
    names = [n for n in RUN_FILES if not args.no_picture or n != "truth.png"]
    _check_outputs([Path(args.out) / name for name in names], overwrite=args.overwrite)
    world = load_world(args.world)
    spec = default_spec(world, args.resolution)
    check_run_outputs(args.out, spec, picture=not args.no_picture, overwrite=args.overwrite)
    order = 0 if args.no_multipath else args.multipath_order
    echo = EchoModel.paper().replace(multipath_order=order)
    if args.margin_db is not None:
        echo = echo.replace(margin_db=args.margin_db)
    trajectory = None
    if args.path is not None:
        trajectory = Trajectory(waypoints=args.path, sweeps=args.sweeps)
    elif args.sweeps is not None:
        if world.path is None:
            raise ConfigError(f"world {world.name!r} has no [robot] path to sweep along")
        trajectory = Trajectory.from_path(world.path, sweeps=args.sweeps)
    odometry = OdometryModel.perfect() if args.perfect_odometry else OdometryModel()
    bar = Progress("simulating", 1)

    def advance(done: int, total: int) -> None:
        bar.total = max(total, 1)
        bar.advance(done - bar.done)

    run = simulate(
        world,
        args.rig,
        trajectory=trajectory,
        echo=echo,
        odometry=odometry,
        rng=args.seed,
        progress=advance,
    )
    bar.close()
    with OutputSet():
        write_run(run, args.out, spec=spec, picture=not args.no_picture, overwrite=args.overwrite)
    print(format_summary(run))
    print(
        f"wrote      {Path(args.out)}/ (readings.csv, truth.npz, summary.json"
        f"{'' if args.no_picture else ', truth.png'})"
    )
    return 0


def cmd_world_show(args: argparse.Namespace) -> int:
    """``respgrid world show WORLD --out world.png``: draw a world and its robot path."""
    from respgrid.sim import load_world
    from respgrid.viz.worlds import save_world_png

    check_file(args.out, "world.png")
    world = load_world(args.world)
    path = save_world_png(world, args.out, overwrite=args.overwrite)
    g = world.geometry
    print(
        f"world {world.name}: {len(g.seg)} walls, {int((g.pt_kind == 0).sum())} corners, "
        f"{int((g.pt_kind == 1).sum())} edges, {len(world.circles)} poles; wrote {path}"
    )
    return 0
