"""The errors respgrid raises on purpose.

Every error a user can act on derives from :class:`RespgridError`; the command line
catches exactly that class, prints ``error: <message>`` and exits with status 1.
Any other exception is a bug and shows its traceback.

::

    RespgridError
     +-- ConfigError          a parameter or option is out of range or unknown
     |    +-- ReadingError    a single reading passed to ``update`` is invalid
     +-- LogFormatError       a log or readings file cannot be read (names file, line, field)
     |    +-- BagFormatError  a ROS bag is corrupt, lacks a topic or holds a type we do not read
     +-- MapFormatError       a map, image or map_server YAML cannot be read or written
     |    +-- StateFormatError  a saved state (.npz) is corrupt, foreign or of another version
     +-- WorldFormatError     a simulator world file is invalid (names file, line, shape)
     +-- RigFormatError       a rig file is invalid (names file, sensor, field)
     +-- OutputExistsError    a writer refuses to overwrite an existing file
     +-- OutputError          an output cannot be created where asked (a parent is a file, ...)
     +-- MissingDependencyError  an optional dependency (an extra) is not installed
"""

from __future__ import annotations

__all__ = [
    "BagFormatError",
    "ConfigError",
    "LogFormatError",
    "MapFormatError",
    "MissingDependencyError",
    "OutputError",
    "OutputExistsError",
    "ReadingError",
    "RespgridError",
    "RigFormatError",
    "StateFormatError",
    "WorldFormatError",
]


class RespgridError(Exception):
    """Base class of every error respgrid raises on purpose."""


class ConfigError(RespgridError, ValueError):
    """A parameter, option or combination of them is invalid."""


class ReadingError(ConfigError):
    """A single reading given to :meth:`ResponseGrid.update` is invalid."""


class LogFormatError(RespgridError):
    """A log or readings file is malformed; the message names file, line and field."""


class BagFormatError(LogFormatError):
    """A ROS bag is truncated or corrupt, lacks a topic, or holds a message type not read."""


class MapFormatError(RespgridError):
    """A map file (state, image, map_server YAML/PGM) is malformed."""


class StateFormatError(MapFormatError):
    """A saved response-grid state is corrupt, of a foreign format or an unknown version."""


class WorldFormatError(RespgridError):
    """A simulator world description is invalid."""


class RigFormatError(RespgridError):
    """A rig (sensor mounting) description is invalid."""


class OutputExistsError(RespgridError, FileExistsError):
    """A writer was asked to write over an existing file without ``overwrite=True``."""


class OutputError(RespgridError, OSError):
    """An output cannot be written where it was asked: a parent is a file, no permission."""


class MissingDependencyError(RespgridError, ImportError):
    """An optional dependency is missing; the message names the extra that installs it."""
