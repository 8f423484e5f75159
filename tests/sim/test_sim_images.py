"""Image-source path lengths in an empty convex room agree with pyroomacoustics to 1 mm."""

from __future__ import annotations

import numpy as np
import pytest

from respgrid.sim import EchoModel, Material, Polyline, World, echo_paths

# A convex pentagon without right angles or parallel walls (so no corner reflectors).
CORNERS = np.array([[0.0, 0.0], [5.0, 0.3], [6.0, 3.5], [2.5, 5.0], [-0.8, 2.6]])
SENSOR = (2.2, 2.0)


def our_lengths(multipath_order: int) -> np.ndarray:
    smooth = {"smooth": Material(name="smooth", reflection=0.9, roughness=0.0)}
    walls = Polyline(name="room", points=CORNERS, closed=True, material="smooth")
    room = World(name="pentagon", materials=smooth, polylines=(walls,))
    # No pattern and a huge margin: every geometric path is heard; blanking 0, range 20 m.
    echo = EchoModel.ideal().replace(
        side_lobes="omni",
        margin_db=400.0,
        blanking=0.0,
        max_range=20.0,
        multipath_order=multipath_order,
    )
    paths = echo_paths(room, SENSOR[0], SENSOR[1], 0.0, echo=echo)
    return np.sort(2.0 * paths["half_path"])


def pyroom_lengths(max_order: int) -> np.ndarray:
    pra = pytest.importorskip("pyroomacoustics")
    room = pra.Room.from_corners(
        CORNERS.T, fs=16000, max_order=max_order, materials=pra.Material(0.5)
    )
    room.add_source(list(SENSOR))
    room.add_microphone(list(SENSOR))
    room.image_source_model()
    source = room.sources[0]
    visible = np.asarray(room.visibility[0][0], dtype=bool)
    order = np.asarray(source.orders)
    keep = visible & (order >= 1)
    d = np.linalg.norm(source.images[:, keep] - np.array(SENSOR)[:, None], axis=0)
    return np.sort(d[d <= 40.0])


@pytest.mark.parametrize(("multipath_order", "max_order"), [(0, 1), (1, 2), (2, 3)])
def test_image_source_lengths_match_pyroomacoustics(multipath_order: int, max_order: int) -> None:
    ours = our_lengths(multipath_order)
    theirs = pyroom_lengths(max_order)
    assert ours.shape == theirs.shape
    np.testing.assert_allclose(ours, theirs, atol=1e-3)


def test_first_order_lengths_by_hand() -> None:
    # Wall (0, 0)-(5, 0.3): distance from (2.2, 2.0) is |0.3*2.2 - 5*2.0| / |(5, 0.3)|
    # = 9.34 / 5.00899 = 1.86465 m, path 3.72930 m.
    assert our_lengths(0)[0] == pytest.approx(2.0 * 9.34 / np.hypot(5.0, 0.3), abs=1e-9)
