"""The reproduction's figure panels: a ragged grid of maps written as one PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from respgrid.core.grid import GridSpec
from respgrid.viz.figures import PanelMap, write_map_panel


def test_map_panel_writes_rows_of_maps(tmp_path: Path) -> None:
    spec = GridSpec(resolution=0.1, shape=(20, 30))
    values = np.full(spec.shape, 0.5)
    values[10, :] = 0.9
    row = [PanelMap(values=values, method=m, title=m) for m in ("bayes", "forward")]
    path = write_map_panel(
        tmp_path / "panel.png",
        [row, row[:1]],  # the second row is shorter: its empty cell is left blank
        spec,
        path_xy=(np.array([0.2, 2.8]), np.array([0.5, 0.5])),
        truth=values > 0.8,
        title="two rows",
    )
    assert path == tmp_path / "panel.png"
    assert path.read_bytes()[:4] == b"\x89PNG"
