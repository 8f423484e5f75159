"""The compile wrappers of the update kernels: LLVM's vectoriser remarks held back, the rest
of standard error passed on."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import respgrid
from respgrid.fusion import kernels


def test_remarks_are_held_back_and_the_rest_passed_on(capfd: pytest.CaptureFixture[str]) -> None:
    with kernels._without_vectoriser_remarks():
        os.write(2, b"remark: <unknown>:0:0: loop not vectorized: Cannot vectorize early exit\n")
        os.write(2, b"warning: something else\n")
        os.write(2, b"remark: an optimisation remark of another kind\n")
    err = capfd.readouterr().err
    assert "loop not vectorized" not in err
    assert "warning: something else\n" in err
    assert "remark: an optimisation remark of another kind\n" in err


def test_standard_error_is_back_afterwards(capfd: pytest.CaptureFixture[str]) -> None:
    with kernels._without_vectoriser_remarks():
        pass
    os.write(2, b"after\n")
    assert capfd.readouterr().err == "after\n"


def _fail_inside() -> None:
    with kernels.compiling_worker():
        os.write(2, b"kept\n")
        raise RuntimeError("inside")


def test_an_error_inside_still_restores_standard_error(capfd: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(RuntimeError, match="inside"):
        _fail_inside()
    os.write(2, b"after\n")
    assert capfd.readouterr().err == "kept\nafter\n"


def test_a_first_compile_prints_no_remark(tmp_path: os.PathLike[str]) -> None:
    # A fresh numba cache, so the variant is compiled under the forced vector width.
    code = (
        "import numpy as np, numba, respgrid\n"
        "numba.set_num_threads(1)\n"
        "spec = respgrid.GridSpec.from_bounds(0.0, 0.0, 2.0, 2.0, resolution=0.1)\n"
        "g = respgrid.ResponseGrid(spec, respgrid.SonarModel(), 'winner-take-all', 2)\n"
        "g.update_many(np.array([1.0]), np.array([1.0]), np.array([0.2]), np.array([0.5]))\n"
        "print(float(g.occupancy().max()) > 0)\n"
    )
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path), RESPGRID_NUMPY_KERNELS="never")
    src = str(Path(respgrid.__file__).resolve().parents[1])  # the package under test
    env["PYTHONPATH"] = os.pathsep.join([src, env.get("PYTHONPATH", "")])
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    assert done.stdout.strip() == "True"
    assert "loop not vectorized" not in done.stderr
    assert done.stderr == ""
