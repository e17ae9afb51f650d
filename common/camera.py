"""A survey camera and the photogrammetry of a mapping pass (as QGroundControl's survey computes it).

A :class:`Camera` is a sensor (width and height in mm), an image (width and height in pixels) and a
lens (focal length in mm), mounted ``landscape`` (the image's width across the track) or ``portrait``
(its height across). Flown at ``altitude_m`` above the ground, straight down:

- ground sample distance ``GSD = sensor_width_mm * altitude_m * 100 / (focal_length_mm *
  image_width_px)`` cm/px (and, the other way, the altitude that gives a target GSD);
- footprint: ``GSD * image_width_px / 100`` by ``GSD * image_height_px / 100`` metres, across and
  along the track as the orientation says;
- line spacing ``footprint_across * (1 - side_overlap)``; camera trigger distance
  ``footprint_along * (1 - front_overlap)`` (what ``DO_SET_CAM_TRIGG_DIST`` takes).

Pure: no I/O. Bad values raise :class:`CameraError` naming the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from common.errors import ComapError

Orientation = Literal["landscape", "portrait"]
ORIENTATIONS: tuple[Orientation, ...] = ("landscape", "portrait")
MAX_OVERLAP = 0.95  # an overlap of 1 would trigger (or lay lines) every 0 m


class CameraError(ComapError, ValueError):
    """A camera or survey value that cannot be used (the message names the field)."""


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise CameraError(f"{name}: must be a finite number > 0, got {value!r}")
    return v


def _overlap(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and 0.0 <= v <= MAX_OVERLAP):
        raise CameraError(f"{name}: must be in [0, {MAX_OVERLAP}], got {value!r}")
    return v


@dataclass(frozen=True)
class Footprint:
    """The ground one image covers, in metres across and along the track."""

    across_m: float
    along_m: float


@dataclass(frozen=True)
class Camera:
    """A camera's datasheet values (see the module docstring)."""

    sensor_width_mm: float
    sensor_height_mm: float
    image_width_px: int
    image_height_px: int
    focal_length_mm: float
    orientation: Orientation = "landscape"
    name: str | None = None

    def __post_init__(self) -> None:
        for field in ("sensor_width_mm", "sensor_height_mm", "focal_length_mm"):
            _positive(field, getattr(self, field))
        for field in ("image_width_px", "image_height_px"):
            v = getattr(self, field)
            if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
                raise CameraError(f"{field}: must be a whole number of pixels > 0, got {v!r}")
        if self.orientation not in ORIENTATIONS:
            raise CameraError(f"orientation: must be one of {list(ORIENTATIONS)}, got {self.orientation!r}")

    def gsd_cm_px(self, altitude_m: float) -> float:
        """Ground sample distance (cm per pixel) at ``altitude_m`` above the ground."""
        alt = _positive("altitude_m", altitude_m)
        return self.sensor_width_mm * alt * 100.0 / (self.focal_length_mm * self.image_width_px)

    def altitude_for_gsd_m(self, gsd_cm_px: float) -> float:
        """The altitude above the ground (m) at which the GSD is ``gsd_cm_px``."""
        gsd = _positive("gsd_cm_px", gsd_cm_px)
        return gsd * self.focal_length_mm * self.image_width_px / (self.sensor_width_mm * 100.0)

    def footprint(self, altitude_m: float) -> Footprint:
        """The ground one image covers at ``altitude_m``, across and along the track."""
        gsd_m = self.gsd_cm_px(altitude_m) / 100.0
        wide, tall = gsd_m * self.image_width_px, gsd_m * self.image_height_px
        return Footprint(wide, tall) if self.orientation == "landscape" else Footprint(tall, wide)

    def line_spacing_m(self, altitude_m: float, side_overlap: float) -> float:
        """Distance between neighbouring mapping lines for ``side_overlap`` (0..0.95)."""
        return self.footprint(altitude_m).across_m * (1.0 - _overlap("side_overlap", side_overlap))

    def trigger_distance_m(self, altitude_m: float, front_overlap: float) -> float:
        """Distance flown between two photos for ``front_overlap`` (0..0.95)."""
        return self.footprint(altitude_m).along_m * (1.0 - _overlap("front_overlap", front_overlap))

    def images_per_line(self, line_length_m: float, altitude_m: float, front_overlap: float) -> int:
        """Photos a line of ``line_length_m`` takes: one at its start, then one per trigger distance."""
        if not (math.isfinite(line_length_m) and line_length_m >= 0.0):
            raise CameraError(f"line_length_m: must be a finite number >= 0, got {line_length_m!r}")
        return int(math.floor(line_length_m / self.trigger_distance_m(altitude_m, front_overlap) + 1e-9)) + 1


__all__ = ["Camera", "CameraError", "Footprint", "MAX_OVERLAP", "ORIENTATIONS", "Orientation"]
