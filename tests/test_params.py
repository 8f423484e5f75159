"""The reading-parameter row and the model row: each column's name and its index agree."""

from __future__ import annotations

from respgrid.core import params
from respgrid.core.cone import G_FRONT_INCLUSIVE, G_SX, Cone
from respgrid.fusion import forgetting, kernels


def test_every_parameter_column_has_its_index_under_its_name() -> None:
    for index, name in enumerate(params.PARAM_COLUMNS):
        assert getattr(params, name.upper()) == index, name
    assert len(params.PARAM_COLUMNS) == params.T
    assert params.FORGETTING_COLUMNS[params.T] == "t"


def test_every_model_column_has_its_index_under_its_name() -> None:
    for index, name in enumerate(params.MODEL_COLUMNS):
        assert getattr(params, "M_" + name.upper()) == index, name


def test_the_cone_scratch_slots_are_the_cone_fields_in_order() -> None:
    assert (0, len(Cone._fields) - 1) == (G_SX, G_FRONT_INCLUSIVE)


def test_the_old_homes_of_the_layouts_name_the_same_tuples() -> None:
    assert kernels.PARAM_COLUMNS is params.PARAM_COLUMNS
    assert kernels.MODEL_COLUMNS is params.MODEL_COLUMNS
    assert forgetting.FORGETTING_COLUMNS is params.FORGETTING_COLUMNS
