"""Valid inputs for every fuzz target, made with respgrid's own writers (no golden files).

``python fuzz/seeds.py DIR`` writes them as ``DIR/<target>/seed-<k>`` (the layout of
``run.py``'s corpora); :func:`seeds` returns them as byte strings.
"""

from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

import numpy as np
from targets import SEPARATOR

__all__ = ["seeds"]


def _join(*parts: bytes) -> bytes:
    return SEPARATOR.join(parts)


def _readings() -> list[bytes]:
    lines = ["t,x,y,theta,range,sensor"]
    lines += [
        f"{0.1 * i},{1 + 0.01 * i},1.5,{0.13 * i},{1 + 0.1 * i if i % 5 else 'inf'},s0"
        for i in range(12)
    ]
    return ["\n".join(lines).encode(), b"# comment\nx,y,theta,range\n0,0,0,1\n1,1,1,nan\n"]


def _textlog() -> list[bytes]:
    spec = b"""no_echo = 5110
time_tolerance = 0.2
[units]
length = "mm"
angle = "tenth-deg"
time = "ms"
[poses]
file = "poses.txt"
columns = { t = 1, x = 2, y = 3, yaw = 4 }
[ranges]
file = "ranges.txt"
columns = { t = 1, ranges = [2, 3] }
[rig]
name = "two"
[[rig.sensor]]
name = "a"
yaw_deg = -30.0
max_range = 5.0
[[rig.sensor]]
name = "b"
x = 0.1
yaw_deg = 30.0
"""
    poses = b"".join(f"{100 * i} {10 * i} {5 * i} {30 * i}\n".encode() for i in range(10))
    ranges = b"".join(f"{100 * i + 20} {800 + i} {5110}\n".encode() for i in range(10))
    one_file = (
        b'rig = "p3dx"\n[poses]\nfile = "poses.txt"\ncolumns = { t = 1, x = 2, y = 3, yaw = 4 }\n'
    )
    return [_join(spec, poses, ranges), _join(one_file, b"t,x,y,yaw\n0,0,0,0\n1,1,0,0\n", b"")]


def _rig() -> list[bytes]:
    from respgrid.io.rigs import BUILTIN_RIGS, rig_to_toml

    return [rig_to_toml(rig).encode() for rig in BUILTIN_RIGS.values()]


def _world() -> list[bytes]:
    from respgrid.sim.world import load_world, world_to_toml

    return [world_to_toml(load_world(name)).encode() for name in ("paper-lab", "mirror-hallway")]


def _mapserver() -> list[bytes]:
    yaml = (
        b"image: map.pgm\nresolution: 0.05\norigin: [-1.0, -2.0, 0.0]\nnegate: 0\n"
        b"occupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n"
    )
    pixels = np.array([[0, 205, 254, 254], [254, 0, 0, 205], [254, 254, 254, 0]], np.uint8)
    pgm = b"P5\n# made by respgrid\n4 3\n255\n" + pixels.tobytes()
    ascii_pgm = b"P2\n2 2\n255\n0 128\n254 205\n"
    return [_join(yaml, pgm), _join(yaml.replace(b"trinary", b"scale"), ascii_pgm)]


def _state() -> list[bytes]:
    from respgrid.core.grid import GridSpec
    from respgrid.mapping.mapper import ResponseGrid
    from respgrid.mapping.tiles import TiledGrid
    from respgrid.pipeline.checkpoint import save_checkpoint

    out = []
    with tempfile.TemporaryDirectory() as tmp:
        fixed = ResponseGrid(
            GridSpec(resolution=0.1, shape=(4, 5)),
            method="dempster-shafer",
            directions=4,
            hits=True,
        )
        fixed.update(0.05, 0.2, 0.0, 0.3)
        out.append(fixed.save(Path(tmp) / "a.npz").read_bytes())
        tiled = TiledGrid(0.1, directions=2, tile_cells=3)
        tiled.update(0.0, 0.0, 1.0, 0.4)
        out.append(tiled.save(Path(tmp) / "b.npz").read_bytes())
        out.append(
            save_checkpoint(Path(tmp) / "c.npz", tiled, done=1, fingerprint="f").read_bytes()
        )
    return out


def _bag_messages(ts: object) -> list[tuple[str, str, float, object]]:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "io"))
    from _bags import odometry, sonar_range, tf, transform

    static = tf(ts, [transform(ts, 0.0, "base_link", "sonar_front", 0.2, 0.0, 0.0)])
    return [
        ("/tf_static", "tf2_msgs/msg/TFMessage", 0.5, static),
        ("/odom", "nav_msgs/msg/Odometry", 1.0, odometry(ts, 1.0, 1.0, 0.0, 0.0)),
        ("/odom", "nav_msgs/msg/Odometry", 2.0, odometry(ts, 2.0, 2.0, 0.0, math.pi / 2)),
        ("/sonar/front", "sensor_msgs/msg/Range", 1.5, sonar_range(ts, 1.5, "sonar_front", 1.0)),
    ]


def _bag(kind: str) -> list[bytes]:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "io"))
    from _bags import typestore, write_bag

    ts = typestore(kind)
    with tempfile.TemporaryDirectory() as tmp:
        if kind == "ros1":
            return [write_bag(Path(tmp) / "run.bag", kind, ts, _bag_messages(ts)).read_bytes()]
        folder = write_bag(Path(tmp) / "run", kind, ts, _bag_messages(ts))
        return [_join((folder / "metadata.yaml").read_bytes(), (folder / "run.mcap").read_bytes())]


_MAKERS = {
    "readings": _readings,
    "textlog": _textlog,
    "rig": _rig,
    "world": _world,
    "mapserver": _mapserver,
    "state": _state,
    "bag1": lambda: _bag("ros1"),
    "mcap": lambda: _bag("mcap"),
}


def seeds(target: str) -> list[bytes]:
    """Valid inputs of ``target`` (a key of ``targets.TARGETS``)."""
    made = _MAKERS[target]()
    return [m if isinstance(m, bytes) else m.encode() for m in made]


def main(argv: list[str]) -> int:
    """Write every target's seeds under ``argv[0]``."""
    root = Path(argv[0]) if argv else Path("fuzz-corpus")
    for name in _MAKERS:
        folder = root / name
        folder.mkdir(parents=True, exist_ok=True)
        for k, data in enumerate(seeds(name)):
            (folder / f"seed-{k}").write_bytes(data)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
