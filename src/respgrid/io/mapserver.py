"""ROS map_server maps: a YAML file and an image, read and written by map_server's rules.

The YAML keys are those of ROS map_server (and nav2_map_server)::

    image: corridor.pgm          # relative to the YAML file's folder
    mode: trinary                # trinary (default), scale or raw
    resolution: 0.05             # metres per pixel
    origin: [-1.0, -2.5, 0.0]    # (x, y, yaw) of the lower-left pixel's outer corner
    negate: 0
    occupied_thresh: 0.65
    free_thresh: 0.196

Pixel to cell, as map_server's ``image_loader`` computes it: the colour channels are averaged
(in trinary mode an alpha channel is averaged in too, a map_server quirk kept here), ``p =
(255 - v) / 255`` (``p = v / 255`` when ``negate``), occupied if ``p > occupied_thresh``, free if
``p < free_thresh``, unknown otherwise; in scale mode a fully transparent pixel is unknown and a
pixel in between gets the OccupancyGrid value ``1 + 98 * ratio`` (ROS 1). For greyscale images
nav2's loader gives the same classes (for colour ones it uses luminance, not the average). One
ROS 1 quirk is not copied: in scale mode it takes an RGB image's blue channel as alpha; here,
as in nav2, an image without an alpha channel is opaque.

What respgrid writes: trinary maps as 8-bit PGM (254 free, 0 occupied, 205 unknown), scale maps
as an 8-bit grey+alpha PNG (alpha 0 marks unknown, since a PGM has no alpha). The thresholds
written are ``occupied_thresh: 0.65`` and ``free_thresh: 0.196``: 205 gives ``p = 50/255 =
0.196078 > 0.196``, so it reloads as unknown even under loaders whose default free threshold is
0.25. Image rows are flipped on writing and reading, so that arrays keep row 0 = lowest y.

PGM images are read and written without Pillow; PNG (and other) images need Pillow, imported
only when such an image is met.
"""

from __future__ import annotations

import io
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from respgrid.core.atomic import atomic_write_bytes, atomic_write_text, check_writable
from respgrid.core.grid import GridSpec
from respgrid.errors import ConfigError, MapFormatError, RespgridError

__all__ = [
    "FREE_PIXEL",
    "OCCUPIED_PIXEL",
    "UNKNOWN_PIXEL",
    "MapServerMap",
    "map_server_yaml",
    "occupancy_grid_values",
    "read_map_server",
    "write_map_server",
]

FREE_PIXEL = 254
OCCUPIED_PIXEL = 0
UNKNOWN_PIXEL = 205
WRITE_OCCUPIED_THRESH = 0.65
WRITE_FREE_THRESH = 0.196
MODES = ("trinary", "scale", "raw")


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class MapServerMap:
    """A map as map_server sees it: geometry, three classes and the pixel probability.

    Parameters
    ----------
    spec : GridSpec
        Resolution, shape ``(rows, cols)`` and origin (lower-left corner, map frame, metres).
    occupied, free, unknown : bool arrays, shape (rows, cols)
        The classes, row 0 = lowest y; exactly one holds in each cell.
    probability : float array, shape (rows, cols)
        map_server's occupancy probability ``p`` of each pixel, in [0, 1]; NaN where the image
        marks the cell unknown by transparency (scale mode).
    mode : str
        ``"trinary"``, ``"scale"`` or ``"raw"``: how the image is to be interpreted.
    occupied_thresh, free_thresh : float
        The YAML thresholds, ``0 <= free_thresh <= occupied_thresh <= 1``.
    """

    spec: GridSpec
    occupied: NDArray[np.bool_]
    free: NDArray[np.bool_]
    unknown: NDArray[np.bool_]
    probability: NDArray[np.float64]
    mode: str = "trinary"
    occupied_thresh: float = WRITE_OCCUPIED_THRESH
    free_thresh: float = WRITE_FREE_THRESH

    def __post_init__(self) -> None:
        shape = self.spec.shape
        for name in ("occupied", "free", "unknown", "probability"):
            value = getattr(self, name)
            if not isinstance(value, np.ndarray) or value.shape != shape:
                got = getattr(value, "shape", type(value).__name__)
                raise ConfigError(f"map: {name} must be an array of shape {shape} (got {got})")
        count = (
            self.occupied.astype(np.int8) + self.free.astype(np.int8) + self.unknown.astype(np.int8)
        )
        if np.any(count != 1):
            bad = int(np.count_nonzero(count != 1))
            raise ConfigError(
                f"map: each cell must be exactly one of occupied, free, unknown ({bad} are not)"
            )
        if self.mode not in MODES:
            raise ConfigError(f"map: mode must be one of {', '.join(MODES)} (got {self.mode!r})")
        if not 0.0 <= self.free_thresh <= self.occupied_thresh <= 1.0:
            raise ConfigError(
                "map: need 0 <= free_thresh <= occupied_thresh <= 1 "
                f"(got {self.free_thresh} and {self.occupied_thresh})"
            )

    @classmethod
    def from_classes(
        cls,
        spec: GridSpec,
        occupied: NDArray[np.bool_],
        free: NDArray[np.bool_],
        probability: NDArray[np.float64] | None = None,
    ) -> MapServerMap:
        """A trinary map from occupied and free masks (every other cell unknown).

        ``probability`` defaults to map_server's ``p`` of the pixels a trinary PGM gets
        (254 free, 0 occupied, 205 unknown).

        Examples
        --------
        >>> spec = GridSpec(resolution=0.1, shape=(1, 3))
        >>> m = MapServerMap.from_classes(spec, np.array([[True, False, False]]),
        ...                               np.array([[False, True, False]]))
        >>> m.unknown.tolist()
        [[False, False, True]]
        """
        occupied = np.asarray(occupied, dtype=bool)
        free = np.asarray(free, dtype=bool) & ~occupied
        unknown = ~(occupied | free)
        if probability is None:
            pixels = np.where(occupied, OCCUPIED_PIXEL, np.where(free, FREE_PIXEL, UNKNOWN_PIXEL))
            probability = (255.0 - pixels) / 255.0
        return cls(
            spec=spec,
            occupied=occupied,
            free=free,
            unknown=unknown,
            probability=np.asarray(probability, dtype=np.float64),
        )


def occupancy_grid_values(m: MapServerMap) -> NDArray[np.int8]:
    """The ``nav_msgs/OccupancyGrid`` data map_server publishes for ``m``, shape (rows, cols).

    -1 unknown, 0 free, 100 occupied; in scale mode an unknown cell with a finite probability
    gets ``1 + 98 * (p - free_thresh) / (occupied_thresh - free_thresh)`` truncated (ROS 1).

    Examples
    --------
    >>> spec = GridSpec(resolution=0.1, shape=(1, 2))
    >>> m = MapServerMap.from_classes(spec, np.array([[True, False]]), np.array([[False, True]]))
    >>> occupancy_grid_values(m).tolist()
    [[100, 0]]
    """
    values = np.full(m.spec.shape, -1, dtype=np.int8)
    values[m.free] = 0
    values[m.occupied] = 100
    if m.mode == "scale":
        between = m.unknown & np.isfinite(m.probability)
        span = max(m.occupied_thresh - m.free_thresh, 1e-12)
        ratio = (m.probability[between] - m.free_thresh) / span
        values[between] = (1.0 + 98.0 * np.clip(ratio, 0.0, 1.0)).astype(np.int8)
    return values


# ---------------------------------------------------------------------------- YAML

_REQUIRED = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
# Digits kept in the origin and resolution written: the grid's own arithmetic leaves float
# noise (-1.2000000000000002) that map_server users read as a bug; 12 significant digits are
# 1e-5 m at 1e7 m, far below any cell.
_DIGITS = 12


def _yaml_error(exc: yaml.YAMLError, source: str) -> MapFormatError:
    """Our message for PyYAML's: file and line, and what was expected."""
    if isinstance(exc, yaml.reader.ReaderError):
        char = exc.character if isinstance(exc.character, str) else chr(exc.character)
        return MapFormatError(
            f"{source}: character {char!r} at offset {exc.position} is not allowed in YAML "
            "(a control character or NUL)"
        )
    context = str(getattr(exc, "context", "") or "")
    mark = getattr(exc, "context_mark", None) or getattr(exc, "problem_mark", None)
    where = source if mark is None else f"{source}:{mark.line + 1}"
    problem = str(getattr(exc, "problem", "") or exc)
    if "quoted scalar" in context:
        return MapFormatError(f"{where}: unterminated quoted string ({problem})")
    if "flow sequence" in context:
        return MapFormatError(f"{where}: expected a one-line list [a, b, c] ({problem})")
    return MapFormatError(
        f"{where}: expected a top-level 'key: value' line of a map_server YAML ({problem})"
    )


def _scalar(node: yaml.Node, where: str) -> str | float | list[float]:
    """A value as the reader uses it: a string, a number, or a list of numbers."""
    if isinstance(node, yaml.ScalarNode):
        if node.style in ("'", '"'):
            return str(node.value)  # quoted: a string, whatever it looks like
        text = str(node.value).strip()
        if text in ("", "~", "null", "Null", "NULL"):
            raise MapFormatError(f"{where}: expected a value, got nothing")
        try:
            return float(text)  # YAML 1.1 reads 5e-2 as a string; map_server's loader does not
        except ValueError:
            return text
    if isinstance(node, yaml.SequenceNode):
        items = node.value
        if not all(isinstance(i, yaml.ScalarNode) for i in items):
            raise MapFormatError(f"{where}: expected a list of numbers, got a nested value")
        try:
            return [float(i.value) for i in items]
        except ValueError:
            raw = ", ".join(str(i.value) for i in items)
            raise MapFormatError(f"{where}: expected a list of numbers, got [{raw!r}]") from None
    raise MapFormatError(f"{where}: expected a value, got a mapping")


def _parse_yaml(text: str, source: str) -> tuple[dict[str, Any], dict[str, int]]:
    """The top-level keys of a map_server YAML, with the line of each (PyYAML's safe parser)."""
    try:
        loader = yaml.SafeLoader(text)
        try:
            node = loader.get_single_node()
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        raise _yaml_error(exc, source) from None
    except RecursionError:
        raise MapFormatError(f"{source}: not a map_server YAML: nested too deeply") from None
    values: dict[str, Any] = {}
    lines: dict[str, int] = {}
    if node is None:
        return values, lines
    if not isinstance(node, yaml.MappingNode):
        line = node.start_mark.line + 1
        raise MapFormatError(
            f"{source}:{line}: expected a top-level 'key: value' line of a map_server YAML"
        )
    for key_node, value_node in node.value:
        number = key_node.start_mark.line + 1
        where = f"{source}:{number}"
        if not isinstance(key_node, yaml.ScalarNode):
            raise MapFormatError(f"{where}: expected a 'key: value' line, got a complex key")
        key = str(key_node.value)
        if key in values:
            raise MapFormatError(f"{where}: key {key!r} repeated (first on line {lines[key]})")
        values[key] = _scalar(value_node, where)
        lines[key] = number
    return values, lines


def _round(value: float) -> float:
    return float(f"{value:.{_DIGITS}g}")


def map_server_yaml(image: str, spec: GridSpec, mode: str) -> str:
    """The map_server YAML of an image named ``image`` over ``spec``, by a real YAML emitter.

    Names are quoted as YAML needs (``'lab #2.pgm'``, escapes for control characters), and
    the origin and resolution are rounded to 12 significant digits (no float noise).

    Examples
    --------
    >>> spec = GridSpec(resolution=0.05, shape=(2, 3), origin=(-1.2000000000000002, 0.1))
    >>> print(map_server_yaml("lab #2.pgm", spec, "trinary"), end="")
    image: 'lab #2.pgm'
    mode: trinary
    resolution: 0.05
    origin: [-1.2, 0.1, 0.0]
    negate: 0
    occupied_thresh: 0.65
    free_thresh: 0.196
    """
    ox, oy = spec.origin
    document = {
        "image": image,
        "mode": mode,
        "resolution": _round(spec.resolution),
        "origin": [_round(ox), _round(oy), 0.0],
        "negate": 0,
        "occupied_thresh": WRITE_OCCUPIED_THRESH,
        "free_thresh": WRITE_FREE_THRESH,
    }
    return yaml.safe_dump(
        document, sort_keys=False, default_flow_style=None, allow_unicode=True, width=1 << 20
    )


def _number(values: dict[str, Any], lines: dict[str, int], key: str, source: str) -> float:
    value = values[key]
    if not isinstance(value, float) or not math.isfinite(value):
        raise MapFormatError(f"{source}:{lines[key]}: {key} must be a finite number, got {value!r}")
    return value


# ---------------------------------------------------------------------------- images


def _read_pgm(data: bytes, source: str) -> NDArray[np.uint8] | None:
    """An 8-bit P5 or P2 image as (height, width) uint8, or None if ``data`` is not a PGM."""
    if data[:2] not in (b"P5", b"P2"):
        return None
    tokens: list[bytes] = []
    pos = 2
    while len(tokens) < 3:
        while pos < len(data) and data[pos : pos + 1].isspace():
            pos += 1
        if pos < len(data) and data[pos : pos + 1] == b"#":
            while pos < len(data) and data[pos : pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < len(data) and not data[pos : pos + 1].isspace() and data[pos : pos + 1] != b"#":
            pos += 1
        if start == pos:
            raise MapFormatError(f"{source}: truncated PGM header")
        tokens.append(data[start:pos])
    try:
        width, height, maxval = (int(t) for t in tokens)
    except ValueError:
        raise MapFormatError(f"{source}: bad PGM header {tokens!r}") from None
    if width < 1 or height < 1 or maxval != 255:
        raise MapFormatError(
            f"{source}: expected an 8-bit PGM (maxval 255, size >= 1x1), "
            f"got {width}x{height} maxval {maxval}"
        )
    if data[:2] == b"P5":
        body = data[pos + 1 : pos + 1 + width * height]
        if len(body) != width * height:
            raise MapFormatError(
                f"{source}: truncated PGM: expected {width * height} pixels, got {len(body)}"
            )
        return np.frombuffer(body, dtype=np.uint8).reshape(height, width).copy()
    try:
        numbers = [int(t) for t in data[pos:].split()]
    except ValueError:
        raise MapFormatError(f"{source}: PGM pixels must be integers") from None
    if len(numbers) != width * height or any(not 0 <= v <= 255 for v in numbers):
        raise MapFormatError(
            f"{source}: expected {width * height} pixels in 0..255, got {len(numbers)}"
        )
    return np.array(numbers, dtype=np.uint8).reshape(height, width)


def _read_image(path: Path) -> NDArray[np.uint8]:
    """Pixels as (height, width, channels) uint8, channels 1 (grey) to 4 (RGBA)."""
    try:
        # Only a regular file is read: a YAML may name any path (/dev/zero, a FIFO).
        if path.exists() and not path.is_file():
            raise MapFormatError(f"{path}: cannot read map image: not a regular file")
        data = path.read_bytes()
    except FileNotFoundError:
        raise MapFormatError(f"{path}: map image not found") from None
    except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the YAML's image name
        raise MapFormatError(f"{path}: cannot read map image: {exc}") from None
    pgm = _read_pgm(data, str(path))
    if pgm is not None:
        return pgm[:, :, None]
    try:
        from PIL import Image, UnidentifiedImageError
    except ImportError:
        raise MapFormatError(
            f"{path}: reading non-PGM images needs Pillow (pip install 'respgrid[viz]')"
        ) from None
    try:
        with warnings.catch_warnings():
            # A header may declare billions of pixels: refuse rather than allocate them.
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            opened = Image.open(io.BytesIO(data))
            opened.load()
        with opened:
            img: Image.Image = opened
            if img.mode == "P":
                img = img.convert("RGBA" if "transparency" in img.info else "RGB")
            elif img.mode == "1":
                img = img.convert("L")
            if img.mode not in ("L", "LA", "RGB", "RGBA"):
                raise MapFormatError(
                    f"{path}: expected an 8-bit grey, grey+alpha, RGB or RGBA image, "
                    f"got mode {img.mode}"
                )
            pixels = np.asarray(img, dtype=np.uint8)
    except (Image.DecompressionBombWarning, Image.DecompressionBombError) as exc:
        raise MapFormatError(f"{path}: image too large to read: {exc}") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise MapFormatError(f"{path}: not a readable image: {exc}") from None
    return pixels if pixels.ndim == 3 else pixels[:, :, None]


# ---------------------------------------------------------------------------- reading


def read_map_server(yaml_path: str | Path) -> MapServerMap:
    """Read a map_server YAML and its image with map_server's pixel rules.

    Parameters
    ----------
    yaml_path : path
        The YAML file; its ``image`` is resolved against the YAML's folder.

    Returns
    -------
    MapServerMap
        Arrays of shape (rows, cols) = (image height, width), row 0 = the image's bottom row.

    Raises
    ------
    MapFormatError
        A missing file or key, a bad value (with file and line), an unsupported image, or an
        origin yaw other than 0 (a rotated map cannot be held by a :class:`GridSpec`).

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> spec = GridSpec(resolution=0.5, shape=(1, 2), origin=(-1.0, 0.0))
    >>> m = MapServerMap.from_classes(spec, np.array([[True, False]]), np.array([[False, True]]))
    >>> _ = write_map_server(d / "m.yaml", m)
    >>> read_map_server(d / "m.yaml").occupied.tolist()
    [[True, False]]
    """
    source = Path(yaml_path)
    try:
        text = source.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MapFormatError(f"{source}: no such map YAML") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MapFormatError(f"{source}: cannot read map YAML: {exc}") from None
    values, lines = _parse_yaml(text, str(source))
    missing = [k for k in _REQUIRED if k not in values]
    if missing:
        raise MapFormatError(
            f"{source}: missing keys {missing}; a map_server YAML needs {', '.join(_REQUIRED)}"
        )
    resolution = _number(values, lines, "resolution", str(source))
    occ_th = _number(values, lines, "occupied_thresh", str(source))
    free_th = _number(values, lines, "free_thresh", str(source))
    origin = values["origin"]
    if not (isinstance(origin, list) and len(origin) == 3 and all(map(math.isfinite, origin))):
        raise MapFormatError(
            f"{source}:{lines['origin']}: origin must be [x, y, yaw], finite, got {origin!r}"
        )
    if abs(origin[2]) > 1e-9:
        raise MapFormatError(
            f"{source}:{lines['origin']}: origin yaw must be 0 (got {origin[2]}); "
            "rotated maps are not supported"
        )
    negate_raw = values["negate"]
    negate_map = {0.0: False, 1.0: True, "true": True, "false": False}
    key = negate_raw.lower() if isinstance(negate_raw, str) else negate_raw
    if not isinstance(key, str | float) or key not in negate_map:
        raise MapFormatError(
            f"{source}:{lines['negate']}: negate must be 0 or 1, got {negate_raw!r}"
        )
    negate = negate_map[key]
    mode = values.get("mode", "trinary")
    if mode not in MODES:
        raise MapFormatError(
            f"{source}:{lines['mode']}: mode must be one of {', '.join(MODES)}, got {mode!r}"
        )
    image_name = values["image"]
    if not isinstance(image_name, str) or not image_name:
        raise MapFormatError(
            f"{source}:{lines['image']}: image must be a file name, got {image_name!r}"
        )
    pixels = _read_image(source.parent / image_name)
    try:
        spec = GridSpec(
            resolution=resolution, shape=pixels.shape[:2], origin=(origin[0], origin[1])
        )
    except ConfigError as exc:
        raise MapFormatError(f"{source}:{lines['resolution']}: {exc}") from None
    try:
        return _classify_pixels(np.flipud(pixels), spec, mode, negate, (occ_th, free_th))
    except RespgridError as exc:
        raise MapFormatError(f"{source}: {exc}") from None


def _classify_pixels(
    pixels: NDArray[np.uint8],
    spec: GridSpec,
    mode: str,
    negate: bool,
    thresholds: tuple[float, float],
) -> MapServerMap:
    occ_th, free_th = thresholds
    channels = pixels.shape[2]
    has_alpha = channels in (2, 4)
    # map_server averages the alpha channel in with the colours in trinary mode.
    avg_channels = channels - 1 if has_alpha and mode != "trinary" else channels
    colour = pixels[:, :, :avg_channels].astype(np.float64).mean(axis=2)
    if negate:
        colour = 255.0 - colour
    if mode == "raw":
        raw = colour.astype(np.int64)
        known = raw <= 100
        probability = np.where(known, raw / 100.0, np.nan)
        occupied = known & (probability > occ_th)
        free = known & (probability < free_th)
    else:
        probability = (255.0 - colour) / 255.0
        occupied = probability > occ_th
        free = probability < free_th
        if mode == "scale" and has_alpha:
            transparent = pixels[:, :, channels - 1] == 0
            occupied &= ~transparent
            free &= ~transparent
            probability = np.where(transparent, np.nan, probability)
    return MapServerMap(
        spec=spec,
        occupied=occupied,
        free=free,
        unknown=~(occupied | free),
        probability=probability,
        mode=mode,
        occupied_thresh=occ_th,
        free_thresh=free_th,
    )


# ---------------------------------------------------------------------------- writing


def _pgm_bytes(image: NDArray[np.uint8]) -> bytes:
    height, width = image.shape
    return f"P5\n{width} {height}\n255\n".encode("ascii") + image.tobytes()


def _png_bytes(image: NDArray[np.uint8]) -> bytes:
    try:
        from PIL import Image
    except ImportError:
        raise ConfigError(
            "writing a scale-mode PNG needs Pillow (pip install 'respgrid[viz]')"
        ) from None
    out = io.BytesIO()
    Image.fromarray(image).save(out, format="PNG")
    return out.getvalue()


def _scale_image(m: MapServerMap) -> NDArray[np.uint8]:
    grey = np.full(m.spec.shape, UNKNOWN_PIXEL, dtype=np.uint8)
    alpha = np.full(m.spec.shape, 255, dtype=np.uint8)
    grey[m.free] = FREE_PIXEL
    grey[m.occupied] = OCCUPIED_PIXEL
    between = m.unknown & np.isfinite(m.probability)
    # Keep an in-between cell in map_server's in-between band, whatever the thresholds.
    low = math.ceil(255.0 * (1.0 - WRITE_OCCUPIED_THRESH))  # p <= 0.65
    high = math.floor(255.0 * (1.0 - WRITE_FREE_THRESH)) - 1  # p > 0.196
    pixel = np.rint(255.0 * (1.0 - m.probability[between]))
    grey[between] = np.clip(pixel, low, high).astype(np.uint8)
    alpha[m.unknown & ~np.isfinite(m.probability)] = 0
    return np.stack([grey, alpha], axis=2)


def write_map_server(
    yaml_path: str | Path, m: MapServerMap, *, mode: str = "trinary", overwrite: bool = False
) -> tuple[Path, Path]:
    """Write ``m`` as a map_server YAML and image, atomically; return ``(yaml, image)`` paths.

    Parameters
    ----------
    yaml_path : path
        The YAML to write; the image goes beside it with the same stem (``.pgm`` for
        ``mode="trinary"``, ``.png`` for ``mode="scale"``).
    m : MapServerMap
        The map. Trinary: 254 free, 0 occupied, 205 unknown. Scale: the same, except that an
        unknown cell with a finite ``probability`` gets the grey of that probability (kept
        within map_server's in-between band) and one with a NaN probability is transparent.
    mode : str
        ``"trinary"`` or ``"scale"``.
    overwrite : bool
        Replace existing files; otherwise :class:`OutputExistsError` if either exists.

    Raises
    ------
    ConfigError
        An unknown mode.
    OutputExistsError
        The YAML or image exists and ``overwrite`` is false (nothing is written).
    """
    if mode not in ("trinary", "scale"):
        raise ConfigError(f"map_server mode must be 'trinary' or 'scale' (got {mode!r})")
    target = Path(yaml_path)
    image_path = target.with_suffix(".pgm" if mode == "trinary" else ".png")
    check_writable(target, overwrite=overwrite)
    check_writable(image_path, overwrite=overwrite)
    if mode == "trinary":
        grey = np.full(m.spec.shape, UNKNOWN_PIXEL, dtype=np.uint8)
        grey[m.free] = FREE_PIXEL
        grey[m.occupied] = OCCUPIED_PIXEL
        data = _pgm_bytes(np.ascontiguousarray(np.flipud(grey)))
    else:
        data = _png_bytes(np.ascontiguousarray(np.flipud(_scale_image(m))))
    text = map_server_yaml(image_path.name, m.spec, mode)
    existed = image_path.exists()
    atomic_write_bytes(image_path, data, overwrite=overwrite)
    try:
        atomic_write_text(target, text, overwrite=overwrite)
    except BaseException:
        if not existed:
            image_path.unlink(missing_ok=True)
        raise
    return target, image_path
