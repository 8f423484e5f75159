"""respgrid: response-grid sonar mapping for mobile robots in specular environments."""

from respgrid.errors import (
    ConfigError,
    LogFormatError,
    MapFormatError,
    OutputExistsError,
    ReadingError,
    RespgridError,
    RigFormatError,
    StateFormatError,
    WorldFormatError,
)
from respgrid.grid import GridSpec, bin_centres, direction_bin, wrap_angle
from respgrid.fusion import Method
from respgrid.mapper import ResponseGrid, UpdateSummary
from respgrid.sonar import SonarModel

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "GridSpec",
    "LogFormatError",
    "MapFormatError",
    "Method",
    "OutputExistsError",
    "ReadingError",
    "RespgridError",
    "ResponseGrid",
    "RigFormatError",
    "SonarModel",
    "StateFormatError",
    "UpdateSummary",
    "WorldFormatError",
    "__version__",
    "bin_centres",
    "direction_bin",
    "wrap_angle",
]
