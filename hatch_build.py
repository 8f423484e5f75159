"""The wheel's build hook: compile respgrid's kernels at install time and ship the machine code.

``pip install .`` builds a wheel and installs it. Before the wheel is written, this hook copies
the package to a temporary folder, runs ``python -m respgrid._warmup`` there (every kernel
variant that ``respgrid demo``, ``respgrid build`` and a live node use at their defaults is
compiled into numba's cache beside the copied sources) and adds those cache files to the
wheel, beside the installed sources. The first command after the install then loads machine
code instead of compiling it (issue 17, item 5; docs/performance.md, "Cold start").

numba keys its cache by the sha256 of each source file, the numba and Python versions and the
host CPU, so the files are valid on the machine that built the wheel with the numba it
installs; elsewhere numba ignores them and compiles as before. The wheel is therefore tagged
for this platform, not ``py3-none-any``.

Nothing here can fail an install: if numba is missing, the warm-up fails or times out, the
wheel is built without the cache files and a line says so. ``RESPGRID_AOT=0`` skips the
step (``pip install`` then takes seconds, and the first run compiles); editable installs
(``pip install -e``) skip it, their kernels compile into the checkout's own cache on first
use.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

try:
    from hatchling.builders.hooks.plugin.interface import BuildHookInterface
except ImportError:  # imported by tests/test_aot_hook.py, not by a build
    BuildHookInterface = object

PACKAGE = "respgrid"
TIMEOUT_S = 1800.0
CACHE_SUFFIXES = (".nbi", ".nbc")


def cache_files(root: Path) -> dict[str, str]:
    """numba's cache files under ``root/respgrid``: absolute path -> path in the wheel."""
    out: dict[str, str] = {}
    for path in sorted((root / PACKAGE).rglob("*")):
        if path.suffix in CACHE_SUFFIXES and path.parent.name == "__pycache__" and path.is_file():
            out[str(path)] = path.relative_to(root).as_posix()
    return out


def warm_copy(source: Path, work: Path, *, timeout: float = TIMEOUT_S) -> tuple[bool, str]:
    """Copy the package ``source`` into ``work`` and compile its kernels there.

    Returns (ok, message). The copy's ``__pycache__`` folders are dropped first, so only
    files compiled now are shipped.
    """
    target = work / PACKAGE
    shutil.copytree(source, target, ignore=shutil.ignore_patterns("__pycache__"))
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_CACHE")}
    # Before, not instead of, the build environment's own path (pip's isolated build puts
    # the hook's dependencies there).
    env["PYTHONPATH"] = os.pathsep.join([str(work), *filter(None, [env.get("PYTHONPATH")])])
    env["RESPGRID_NUMPY_KERNELS"] = "never"
    start = time.perf_counter()
    try:
        done = subprocess.run(
            [sys.executable, "-m", f"{PACKAGE}._warmup"],
            cwd=work,
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return False, f"the warm-up did not finish ({exc})"
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["no output"]
        return False, f"the warm-up failed (exit {done.returncode}: {tail[0]})"
    return True, f"compiled the kernels in {seconds:.0f} s"


class CustomBuildHook(BuildHookInterface):  # type: ignore[misc]
    """Adds the compiled kernels to standard (not editable) wheels."""

    def initialize(self, version: str, build_data: dict) -> None:  # type: ignore[type-arg]
        if version != "standard" or os.environ.get("RESPGRID_AOT", "1") == "0":
            return
        source = Path(self.root) / "src" / PACKAGE
        self._work = Path(tempfile.mkdtemp(prefix="respgrid-aot-"))
        ok, message = warm_copy(source, self._work)
        files = cache_files(self._work) if ok else {}
        if not files:
            print(f"respgrid: {message}; the wheel ships no compiled kernels", file=sys.stderr)
            return
        print(f"respgrid: {message}; shipping {len(files)} cache files", file=sys.stderr)
        build_data["force_include"].update(files)
        build_data["pure_python"] = False
        build_data["infer_tag"] = True

    def finalize(self, version: str, build_data: dict, artifact_path: str) -> None:  # type: ignore[type-arg]
        work = getattr(self, "_work", None)
        if work is not None:
            shutil.rmtree(work, ignore_errors=True)
