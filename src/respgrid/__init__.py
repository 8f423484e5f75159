"""respgrid: response-grid sonar mapping for mobile robots in specular environments."""

from respgrid._version import __version__
from respgrid.diagnostics import Diagnostics, diagnose
from respgrid.errors import (
    BagFormatError,
    ConfigError,
    LogFormatError,
    MapFormatError,
    MissingDependencyError,
    OutputExistsError,
    ReadingError,
    RespgridError,
    RigFormatError,
    StateFormatError,
    WorldFormatError,
)
from respgrid.forward import FitReport, ForwardMap, ForwardOptions, forward_map
from respgrid.fusion import Method
from respgrid.grid import GridSpec, bin_centres, direction_bin, wrap_angle
from respgrid.mapper import ResponseGrid, UpdateSummary
from respgrid.merge import Transform2D, merge, transform_grid
from respgrid.sonar import SonarModel
from respgrid.tiles import GridRecipe, TiledGrid

__all__ = [
    "BagFormatError",
    "ConfigError",
    "Diagnostics",
    "FitReport",
    "ForwardMap",
    "ForwardOptions",
    "GridRecipe",
    "GridSpec",
    "LogFormatError",
    "MapFormatError",
    "Method",
    "MissingDependencyError",
    "OutputExistsError",
    "ReadingError",
    "RespgridError",
    "ResponseGrid",
    "RigFormatError",
    "SonarModel",
    "StateFormatError",
    "TiledGrid",
    "Transform2D",
    "UpdateSummary",
    "WorldFormatError",
    "__version__",
    "bin_centres",
    "diagnose",
    "direction_bin",
    "forward_map",
    "merge",
    "transform_grid",
    "wrap_angle",
]
