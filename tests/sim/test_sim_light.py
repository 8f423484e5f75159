"""The simulator runs on numpy and numba alone: no matplotlib, PIL or pyroomacoustics.

(scipy is not checked: numba itself imports it when it is installed; the simulator's J1 is its
own, see test_sim_physics.)
"""

from __future__ import annotations

import subprocess
import sys


def test_simulating_imports_no_heavy_or_test_only_packages() -> None:
    code = (
        "import sys; from respgrid.sim import simulate; run = simulate('paper-lab', rng=0); "
        "run.truth(); heavy = [m for m in ('matplotlib', 'PIL', 'pyroomacoustics') "
        "if m in sys.modules]; print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
