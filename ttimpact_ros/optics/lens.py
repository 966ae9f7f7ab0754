"""Calibration and projection model of the 360 deg annular (panoramic) lens.

The raw sensor image holds the panorama as an annulus around the image centre: the radius
encodes elevation, the polar angle encodes azimuth. :class:`LensCalibration` holds the
calibration (kept in ``config/lens.yaml``) and maps raw pixels to view directions and back.
The simulator renders raw annular frames through :meth:`LensCalibration.pixel_directions`;
the unwrapper (:mod:`ttimpact_ros.optics.unwrap`) inverts the same model through
:meth:`LensCalibration.direction_to_pixel`, so both sides share one definition.

Conventions
-----------
Raw pixel coordinates: ``x`` is the column, ``y`` the row (downwards), integer values at pixel
centres (OpenCV's convention). The *image angle* of a pixel is measured counterclockwise *as
the image is displayed* (``y`` down), from the ``+x`` axis::

    image_angle = atan2(-(y - centre_y), x - centre_x)      # degrees

Azimuth follows REP-103 (0 = heading/FRONT, +90 = LEFT, see :mod:`ttimpact_ros.core.geometry`).
``heading_angle_deg`` is the image angle at which the heading (FRONT) appears. With
``mirror = False`` azimuth grows counterclockwise in the displayed image
(``azimuth = image_angle - heading_angle_deg``); with ``mirror = True`` it grows clockwise
(``azimuth = heading_angle_deg - image_angle``), as when the optics reverse the scene (a camera
looking up through a lens or at a convex mirror sees LEFT and RIGHT swapped).

Radius encodes elevation between ``inner_radius_px`` and ``outer_radius_px``: with
``outer_is_top = True`` the outer circle images ``elevation_max_deg`` and the inner circle
``elevation_min_deg`` (the other way round when ``False``). The normalised radius
``t = (r - r_inner) / (r_outer - r_inner)`` maps to the normalised elevation fraction
``f`` by ``radial_mapping``:

- ``"linear"``: ``f = t`` (an equidistant lens: constant pixels per degree of elevation);
- ``"polynomial"``: ``f = sum_k c_k t^k`` for ``k = 1 .. len(radial_coeffs)`` (no constant
  term); the coefficients must give ``f(1) = 1`` and ``f`` strictly increasing on ``[0, 1]``.

and ``elevation = el_inner + f * (el_outer - el_inner)``.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from ttimpact_ros.core.config_files import REPO_CONFIG_DIR, find_config

#: The project's lens calibration file (``config/lens.yaml`` at the repository root, or the
#: installed ``share/ttimpact_ros/config/lens.yaml``).

RADIAL_MAPPINGS: tuple[str, ...] = ("linear", "polynomial")

#: Largest image side accepted (pixels): anything larger is taken as a corrupt calibration.
MAX_IMAGE_SIDE: int = 1 << 15


def default_lens_path() -> Path:
    """Path of the default calibration file ``config/lens.yaml``: the source tree first
    (editable install), then the ament share directories
    (:func:`ttimpact_ros.core.config_files.find_config`)."""
    return find_config("lens.yaml") or REPO_CONFIG_DIR / "lens.yaml"


def _wrap180(deg: np.ndarray) -> np.ndarray:
    """Wrap angles (degrees) to (-180, 180], the convention of ``geometry.azimuth_of_column``."""
    return -np.mod(-np.asarray(deg, dtype=float) + 180.0, 360.0) + 180.0


@dataclass(frozen=True)
class LensCalibration:
    """Calibration of the annular lens on the sensor.

    Parameters
    ----------
    width, height : int
        Raw image size in pixels (default 1936 x 1216, the paper's sensor).
    centre_x, centre_y : float
        Optical centre of the annulus in raw pixel coordinates (pixels; integer = pixel centre).
    inner_radius_px, outer_radius_px : float
        Radii of the inner and outer circles of the annulus (pixels).
    elevation_max_deg, elevation_min_deg : float
        Elevation imaged at the top and bottom edges of the field of view (degrees; the paper's
        lens: +38 and -15).
    outer_is_top : bool
        True when the outer circle images ``elevation_max_deg``.
    radial_mapping : str
        ``"linear"`` or ``"polynomial"`` (see the module docstring).
    radial_coeffs : tuple of float
        Polynomial coefficients ``c_1 .. c_n`` of the normalised radial mapping (only for
        ``"polynomial"``).
    heading_angle_deg : float
        Image angle (degrees, counterclockwise as displayed, from ``+x``) of the heading.
    mirror : bool
        True when azimuth grows clockwise in the displayed image.
    acceptance_fwhm_deg : float
        Full width at half maximum of the Gaussian acceptance angle of one working-image pixel
        (degrees). The default 2.0 deg equals the 2 deg column pitch of the 36 x 180 working
        image (acceptance angle = interommatidial angle, the usual insect-eye ratio, which
        keeps aliasing low without discarding resolution).

    Raises
    ------
    ValueError
        On construction, naming the offending field, when the calibration is impossible (the
        annulus leaves the image, radii out of order, elevation limits inverted, ...).
    """

    width: int = 1936
    height: int = 1216
    centre_x: float = 967.5
    centre_y: float = 607.5
    inner_radius_px: float = 200.0
    outer_radius_px: float = 590.0
    elevation_max_deg: float = 38.0
    elevation_min_deg: float = -15.0
    outer_is_top: bool = True
    radial_mapping: str = "linear"
    radial_coeffs: tuple[float, ...] = field(default=())
    heading_angle_deg: float = 90.0
    mirror: bool = False
    acceptance_fwhm_deg: float = 2.0

    # ------------------------------------------------------------------ validation
    def __post_init__(self) -> None:
        # Coerce YAML-ish inputs (lists, ints for floats) so equality and hashing behave.
        object.__setattr__(self, "radial_coeffs", tuple(float(c) for c in self.radial_coeffs))
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or int(v) != v:
                raise ValueError(f"lens calibration: {name} must be an integer, got {v!r}")
            if not 1 <= int(v) <= MAX_IMAGE_SIDE:
                raise ValueError(
                    f"lens calibration: {name}={v} px is outside 1..{MAX_IMAGE_SIDE}")
            object.__setattr__(self, name, int(v))
        for name in ("centre_x", "centre_y", "inner_radius_px", "outer_radius_px",
                     "elevation_max_deg", "elevation_min_deg", "heading_angle_deg",
                     "acceptance_fwhm_deg"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise ValueError(f"lens calibration: {name} must be a number, got {v!r}")
            if not math.isfinite(float(v)):
                raise ValueError(f"lens calibration: {name} must be finite, got {v!r}")
            object.__setattr__(self, name, float(v))
        for name in ("outer_is_top", "mirror"):
            v = getattr(self, name)
            if not isinstance(v, (bool, np.bool_)):
                raise ValueError(f"lens calibration: {name} must be true or false, got {v!r}")
            object.__setattr__(self, name, bool(v))
        # Centre and radii: the whole annulus must lie on the sensor (pixel centres span
        # -0.5 .. size - 0.5), otherwise part of the panorama would be read from nowhere.
        if not -0.5 <= self.centre_x <= self.width - 0.5:
            raise ValueError(f"lens calibration: centre_x={self.centre_x} px is outside the "
                             f"image (width {self.width})")
        if not -0.5 <= self.centre_y <= self.height - 0.5:
            raise ValueError(f"lens calibration: centre_y={self.centre_y} px is outside the "
                             f"image (height {self.height})")
        if self.inner_radius_px < 0:
            raise ValueError(
                f"lens calibration: inner_radius_px={self.inner_radius_px} must be >= 0")
        if self.outer_radius_px <= self.inner_radius_px + 1.0:
            raise ValueError(
                f"lens calibration: outer_radius_px={self.outer_radius_px} must exceed "
                f"inner_radius_px={self.inner_radius_px} by more than 1 px")
        room = min(self.centre_x + 0.5, self.width - 0.5 - self.centre_x,
                   self.centre_y + 0.5, self.height - 0.5 - self.centre_y)
        if self.outer_radius_px > room + 1e-9:
            raise ValueError(
                f"lens calibration: outer_radius_px={self.outer_radius_px} leaves the "
                f"{self.width} x {self.height} image around centre ({self.centre_x}, "
                f"{self.centre_y}); at most {room:g} px fits")
        for name in ("elevation_max_deg", "elevation_min_deg"):
            v = getattr(self, name)
            if not -90.0 <= v <= 90.0:
                raise ValueError(f"lens calibration: {name}={v} must be within -90..90 deg")
        if self.elevation_max_deg <= self.elevation_min_deg:
            raise ValueError(
                f"lens calibration: elevation_max_deg={self.elevation_max_deg} must exceed "
                f"elevation_min_deg={self.elevation_min_deg}")
        if self.radial_mapping not in RADIAL_MAPPINGS:
            raise ValueError(f"lens calibration: radial_mapping={self.radial_mapping!r} is not "
                             f"one of {', '.join(RADIAL_MAPPINGS)}")
        if self.radial_mapping == "polynomial":
            c = self.radial_coeffs
            if not c or not all(math.isfinite(x) for x in c):
                raise ValueError("lens calibration: radial_coeffs must be a non-empty list of "
                                 "finite numbers for radial_mapping 'polynomial'")
            if abs(sum(c) - 1.0) > 1e-6:
                raise ValueError(f"lens calibration: radial_coeffs must sum to 1 (f(1) = 1), "
                                 f"they sum to {sum(c):g}")
            t = np.linspace(0.0, 1.0, 1001)
            if np.any(np.diff(self._radial_fraction(t)) <= 0):
                raise ValueError("lens calibration: radial_coeffs do not give a strictly "
                                 "increasing mapping on the annulus")
        elif self.radial_coeffs:
            raise ValueError("lens calibration: radial_coeffs are only used with "
                             "radial_mapping 'polynomial'; remove them or change the mapping")
        if not 0.0 < self.acceptance_fwhm_deg <= 30.0:
            raise ValueError(f"lens calibration: acceptance_fwhm_deg={self.acceptance_fwhm_deg}"
                             f" must be in (0, 30] deg")

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "LensCalibration":
        """Build from a mapping of field names; unknown keys raise ValueError naming them."""
        if not isinstance(data, Mapping):
            raise ValueError(f"lens calibration: expected a mapping of fields, got "
                             f"{type(data).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"lens calibration: unknown field(s) {', '.join(map(str, unknown))}"
                             f"; known: {', '.join(sorted(names))}")
        kwargs = dict(data)
        if "radial_coeffs" in kwargs:
            rc = kwargs["radial_coeffs"]
            if rc is None:
                rc = ()
            if not isinstance(rc, (list, tuple)):
                raise ValueError(f"lens calibration: radial_coeffs must be a list, got {rc!r}")
            kwargs["radial_coeffs"] = tuple(rc)
        return cls(**kwargs)

    @classmethod
    def from_yaml(cls, path: str | Path) -> "LensCalibration":
        """Load a calibration YAML file (flat mapping of field names, optionally under a
        top-level ``lens:`` key).

        Raises
        ------
        OSError
            The file cannot be read.
        ValueError
            The YAML is malformed or the calibration is invalid (message names the field).
        """
        text = Path(path).read_text()
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ValueError(f"lens calibration {path}: not valid YAML: "
                             f"{str(exc).splitlines()[0]}") from None
        if isinstance(data, Mapping) and set(data) == {"lens"}:
            data = data["lens"]
        try:
            return cls.from_dict(data or {})
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None

    @classmethod
    def default(cls) -> "LensCalibration":
        """The project calibration, loaded from ``config/lens.yaml``."""
        return cls.from_yaml(default_lens_path())

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["radial_coeffs"] = list(self.radial_coeffs)
        return d

    def to_yaml(self, path: str | Path | None = None) -> str:
        """Serialise to YAML (field order as declared); also write it to ``path`` if given."""
        text = yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None)
        if path is not None:
            Path(path).write_text(text)
        return text

    def replace(self, **changes: Any) -> "LensCalibration":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ model
    @property
    def shape(self) -> tuple[int, int]:
        """Raw image shape ``(height, width)``."""
        return (self.height, self.width)

    @property
    def _el_inner_outer(self) -> tuple[float, float]:
        if self.outer_is_top:
            return self.elevation_min_deg, self.elevation_max_deg
        return self.elevation_max_deg, self.elevation_min_deg

    def _radial_fraction(self, t: np.ndarray) -> np.ndarray:
        """Normalised elevation fraction f(t) of the normalised radius t."""
        if self.radial_mapping == "linear":
            return np.asarray(t, dtype=float)
        t = np.asarray(t, dtype=float)
        f = np.zeros_like(t)
        for k, c in enumerate(self.radial_coeffs, start=1):
            f = f + c * t ** k
        return f

    def _radial_fraction_inverse(self, f: np.ndarray) -> np.ndarray:
        """Normalised radius t of the elevation fraction f (inverse of ``_radial_fraction``)."""
        f = np.asarray(f, dtype=float)
        if self.radial_mapping == "linear":
            return f
        # Monotone by validation, so a dense table plus linear interpolation inverts it; the
        # table error (< 1e-7 of the radial span) is far below a pixel.
        t = np.linspace(0.0, 1.0, 20001)
        return np.interp(f, self._radial_fraction(t), t, left=np.nan, right=np.nan)

    def radius_of_elevation(self, elevation_deg: np.ndarray | float) -> np.ndarray | float:
        """Radius (pixels) at which an elevation is imaged; NaN outside the field of view."""
        el_in, el_out = self._el_inner_outer
        f = (np.asarray(elevation_deg, dtype=float) - el_in) / (el_out - el_in)
        f = np.where((f >= -1e-12) & (f <= 1 + 1e-12), np.clip(f, 0.0, 1.0), np.nan)
        t = self._radial_fraction_inverse(f)
        r = self.inner_radius_px + t * (self.outer_radius_px - self.inner_radius_px)
        return float(r) if np.ndim(r) == 0 else r

    def elevation_of_radius(self, radius_px: np.ndarray | float) -> np.ndarray | float:
        """Elevation (degrees) imaged at a radius; NaN outside the annulus."""
        r = np.asarray(radius_px, dtype=float)
        t = (r - self.inner_radius_px) / (self.outer_radius_px - self.inner_radius_px)
        inside = (t >= 0.0) & (t <= 1.0)
        el_in, el_out = self._el_inner_outer
        el = el_in + self._radial_fraction(np.clip(t, 0.0, 1.0)) * (el_out - el_in)
        el = np.where(inside, el, np.nan)
        return float(el) if np.ndim(el) == 0 else el

    def azimuth_of_image_angle(self, image_angle_deg: np.ndarray | float) -> np.ndarray | float:
        """REP-103 azimuth (degrees, (-180, 180]) of an image angle (degrees)."""
        a = np.asarray(image_angle_deg, dtype=float)
        az = _wrap180(self.heading_angle_deg - a if self.mirror else a - self.heading_angle_deg)
        return float(az) if np.ndim(az) == 0 else az

    def image_angle_of_azimuth(self, azimuth_deg: np.ndarray | float) -> np.ndarray | float:
        """Image angle (degrees) at which an azimuth appears (inverse of the above)."""
        az = np.asarray(azimuth_deg, dtype=float)
        a = self.heading_angle_deg - az if self.mirror else self.heading_angle_deg + az
        a = _wrap180(a)
        return float(a) if np.ndim(a) == 0 else a

    def pixel_directions(self, dtype: type = np.float64) -> tuple[np.ndarray, np.ndarray]:
        """View direction of every raw pixel centre.

        Returns
        -------
        azimuth_deg, elevation_deg : ndarray, shape (height, width)
            REP-103 azimuth in (-180, 180] and elevation (degrees) of each pixel centre; NaN
            for pixels outside the annulus (outside ``outer_radius_px`` or inside
            ``inner_radius_px``).
        """
        y, x = np.mgrid[0:self.height, 0:self.width]
        dx = x - self.centre_x
        dy = y - self.centre_y
        r = np.hypot(dx, dy)
        el = np.asarray(self.elevation_of_radius(r))
        az = np.asarray(self.azimuth_of_image_angle(np.degrees(np.arctan2(-dy, dx))))
        az = np.where(np.isnan(el), np.nan, az)
        return az.astype(dtype, copy=False), el.astype(dtype, copy=False)

    def direction_to_pixel(self, azimuth_deg: np.ndarray | float,
                           elevation_deg: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Raw pixel coordinates ``(x, y)`` (pixels; integer = pixel centre) of view directions.

        NaN where the elevation is outside the lens's field of view.
        """
        az = np.asarray(azimuth_deg, dtype=float)
        r = np.asarray(self.radius_of_elevation(elevation_deg), dtype=float)
        a = np.radians(np.asarray(self.image_angle_of_azimuth(az), dtype=float))
        x = self.centre_x + r * np.cos(a)
        y = self.centre_y - r * np.sin(a)
        return x, y

    def __str__(self) -> str:  # one line for logs and `ttimpact info`
        return (f"LensCalibration({self.width}x{self.height}, centre=({self.centre_x:g}, "
                f"{self.centre_y:g}), r={self.inner_radius_px:g}..{self.outer_radius_px:g} px, "
                f"el={self.elevation_min_deg:g}..{self.elevation_max_deg:g} deg, "
                f"{self.radial_mapping}, heading={self.heading_angle_deg:g} deg, "
                f"mirror={self.mirror})")
