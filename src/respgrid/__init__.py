"""respgrid: response-grid sonar mapping for mobile robots in specular environments."""

# First, _interrupt: Ctrl-C while the respgrid command imports exits quietly (status 130);
# _moved installs the 0.1 module paths (see the end of this file).
from respgrid import _interrupt, _moved  # noqa: F401
from respgrid._version import __version__
from respgrid.core.grid import GridSpec, bin_centres, direction_bin, wrap_angle
from respgrid.core.sonar import SonarModel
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
from respgrid.mapping.diagnostics import Diagnostics, diagnose
from respgrid.mapping.mapper import ResponseGrid, UpdateSummary
from respgrid.mapping.merge import Transform2D, merge, transform_grid
from respgrid.mapping.tiles import GridRecipe, TiledGrid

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

_moved.alias_loaded()
