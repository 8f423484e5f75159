"""The wheel's build hook (hatch_build.py): it compiles a copy of the package and ships numba's
cache; a failure ships nothing and never fails the build."""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _hook():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("hatch_build", REPO / "hatch_build.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _package(root: Path, warmup: str) -> Path:
    """A fake ``respgrid`` package: a cached kernel in ``k.py`` and the given ``_warmup``."""
    pkg = root / "respgrid"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "k.py").write_text(
        textwrap.dedent(
            """
            import numba

            @numba.njit(cache=True)
            def twice(x):
                return 2.0 * x
            """
        )
    )
    (pkg / "_warmup.py").write_text(textwrap.dedent(warmup))
    stale = pkg / "__pycache__"
    stale.mkdir()
    (stale / "old.nbi").write_bytes(b"not ours")
    return pkg


def test_cache_files_are_numba_files_under_the_package(tmp_path: Path) -> None:
    hook = _hook()
    cache = tmp_path / "respgrid" / "sim" / "__pycache__"
    cache.mkdir(parents=True)
    for name in ("kernel._f-3.py311.nbi", "kernel._f-3.py311.1.nbc", "kernel.cpython-311.pyc"):
        (cache / name).write_bytes(b"x")
    (tmp_path / "respgrid" / "sim" / "stray.nbi").write_bytes(b"x")  # not in __pycache__
    files = hook.cache_files(tmp_path)
    assert sorted(files.values()) == [
        "respgrid/sim/__pycache__/kernel._f-3.py311.1.nbc",
        "respgrid/sim/__pycache__/kernel._f-3.py311.nbi",
    ]
    assert all(Path(k).is_absolute() and Path(k).exists() for k in files)


def test_warm_copy_compiles_into_the_copy_and_the_cache_moves(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    hook = _hook()
    source = _package(tmp_path / "src", "from respgrid.k import twice\ntwice(1.5)\n")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))  # the hook drops it
    work = tmp_path / "work"
    work.mkdir()
    ok, message = hook.warm_copy(source, work)
    assert ok, message
    files = hook.cache_files(work)
    names = sorted(Path(v).name for v in files.values())
    assert len(names) == 2
    assert names[0].startswith("k.twice-")
    assert "old.nbi" not in names
    assert not (tmp_path / "elsewhere").exists()
    # Installed elsewhere (new paths, new file times), the shipped cache is what loads.
    installed = tmp_path / "site" / "respgrid"
    shutil.copytree(work / "respgrid", installed)
    os.utime(installed / "k.py", (1.0, 1.0))
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_CACHE")}
    env["PYTHONPATH"] = str(installed.parent)
    done = subprocess.run(
        [sys.executable, "-c", "from respgrid.k import twice; twice(2.0); "
         "s = twice.stats; print(sum(s.cache_hits.values()), sum(s.cache_misses.values()))"],
        env=env, capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert done.stdout.split() == ["1", "0"], done.stdout + done.stderr


def test_a_failing_warm_up_ships_nothing(tmp_path: Path) -> None:
    hook = _hook()
    source = _package(tmp_path / "src", "raise SystemExit('no numba here')\n")
    work = tmp_path / "work"
    work.mkdir()
    ok, message = hook.warm_copy(source, work)
    assert not ok
    assert message == "the warm-up failed (exit 1: no numba here)"


def test_a_warm_up_that_hangs_is_stopped(tmp_path: Path) -> None:
    hook = _hook()
    source = _package(tmp_path / "src", "import time\ntime.sleep(60)\n")
    work = tmp_path / "work"
    work.mkdir()
    ok, message = hook.warm_copy(source, work, timeout=1.0)
    assert not ok
    assert message.startswith("the warm-up did not finish")


@pytest.mark.parametrize(
    ("version", "aot", "warmup", "shipped"),
    [
        ("standard", "1", "from respgrid.k import twice\ntwice(1.0)\n", True),
        ("standard", "1", "raise SystemExit(3)\n", False),
        ("standard", "0", "from respgrid.k import twice\ntwice(1.0)\n", False),
        ("editable", "1", "from respgrid.k import twice\ntwice(1.0)\n", False),
    ],
)
def test_the_hook_adds_the_files_to_standard_wheels_only(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    version: str,
    aot: str,
    warmup: str,
    shipped: bool,
) -> None:
    hook_module = _hook()
    _package(tmp_path / "src", warmup)
    monkeypatch.setenv("RESPGRID_AOT", aot)

    class Hook(hook_module.CustomBuildHook):  # type: ignore[misc,name-defined]
        root = str(tmp_path)  # hatchling's property (or nothing, without hatchling)

    hook = Hook.__new__(Hook)
    build_data: dict[str, object] = {"force_include": {}, "pure_python": True, "infer_tag": False}
    hook.initialize(version, build_data)
    files = build_data["force_include"]
    assert isinstance(files, dict)
    assert bool(files) is shipped
    assert build_data["pure_python"] is (not shipped)
    assert build_data["infer_tag"] is shipped
    if version == "standard" and aot == "1" and not shipped:
        assert "the wheel ships no compiled kernels" in capsys.readouterr().err
    hook.finalize(version, build_data, "")
    assert not any(Path(k).exists() for k in files)  # the work folder is gone
