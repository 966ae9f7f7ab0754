"""Renderers: the panoramic working-resolution camera and the raw annular camera.

:class:`PanoramicCamera` renders a scene straight to the working image (36 x 180 by default,
:mod:`ttimpact_ros.core.geometry`'s layout) with the optical blur the paper applies before
downsampling (3.1: "an optical blur was then applied to mimic the acceptance angles of
biology"): scene radiance is point-sampled on a supersampling grid (``oversample`` samples
per pixel along each axis) and reduced by the Gaussian acceptance function. The blur model
is the optics front end's (:mod:`ttimpact_ros.optics.unwrap`): an isotropic Gaussian of
``acceptance_fwhm_deg`` in (azimuth, elevation) degrees of the panorama, integrated over each
sample's cell, wrapped in azimuth and truncated at the field of view's top and bottom (no light
from outside the lens's -15..+38 deg), each output's weights normalised to sum 1. Rendering an
annular raw frame and unwrapping it therefore gives the same working image.

:class:`AnnularCamera` renders the full-resolution raw annular image (1936 x 1216) through the
lens model :class:`ttimpact_ros.optics.lens.LensCalibration` (each raw pixel's view direction),
for testing the optics path. It is slow (about half a second per frame); the
working-resolution camera is the one to use for recordings.

Speed (the reason for the layout): every surface is vertical or the floor, so per frame the
ray-primitive intersections are computed once per sample *azimuth* (540 of them), and each
sample's radiance is one lookup ``texels[int(AC + B * tan(elevation))]`` into packed,
column-major, mip-mapped radiance textures (:class:`ttimpact_ros.sim.scene.CompiledScene`),
with ``AC, B`` chosen per (visible layer, azimuth), interpolated linearly along the
surface's horizontal axis (each texel stores its difference to the next column too) so a
moving texture moves smoothly. Mip levels are picked per azimuth from the sample
footprint (texels no larger than it), and cylinder silhouettes are box-filtered across each
sample's footprint, so a moving target does not flicker from frame to frame.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

from ttimpact_ros.core import geometry
from ttimpact_ros.core.filters import FWHM_TO_SIGMA
from ttimpact_ros.optics.lens import LensCalibration
from ttimpact_ros.optics.unwrap import gaussian_cell_weights

from .motion import Pose2D
from .scene import CompiledScene, Scene

__all__ = ["AnnularCamera", "PanoramicCamera", "FWHM_TO_SIGMA"]

_TWO_PI: float = 2.0 * math.pi

#: Smallest cosine of incidence used to widen the texture footprint at grazing angles.
_MIN_COS_INC: float = 0.1


@dataclass
class _Hits:
    """Every object along every horizontal ray: arrays (n_objects, n).

    ``t`` distance (inf = miss), ``u`` texture coordinate (mm), ``c`` cos(incidence). For
    the cylinders (the first ``n_cylinders`` rows) also ``margin``, the signed angle (rad)
    from the ray to the silhouette (> 0 inside), and ``tca``, the distance to the ray's
    closest approach to the axis; for a near miss ``u`` is the silhouette point nearest the
    ray, so a miss can be turned into a grazing hit for edge antialiasing.
    """

    t: np.ndarray
    u: np.ndarray
    c: np.ndarray
    margin: np.ndarray
    tca: np.ndarray

    def take(self, idx: np.ndarray) -> "_Hits":
        return _Hits(self.t[:, idx], self.u[:, idx], self.c[:, idx], self.margin[:, idx],
                     self.tca[:, idx])


def _object_hits(cs: CompiledScene, cx: np.ndarray, cy: np.ndarray, dx: np.ndarray,
                 dy: np.ndarray) -> _Hits:
    """Intersections of every object with every horizontal ray.

    Rays start at ``(cx, cy)`` (arrays broadcastable to ``dx``) with unit directions
    ``(dx, dy)`` of shape (n,).
    """
    n = dx.shape[-1]
    ts, us, cs_ = [], [], []
    margin = tca = np.empty((0, n))
    if cs.n_cylinders:
        c = cs.cyl
        wx = c[:, 0:1] - cx
        wy = c[:, 1:2] - cy
        tca = wx * dx + wy * dy
        r = c[:, 2:3]
        d2 = np.maximum(wx * wx + wy * wy - tca * tca, 0.0)
        disc = r * r - d2
        sq = np.sqrt(np.maximum(disc, 0.0))
        t = tca - sq
        valid = (disc >= 0.0) & (t > 1e-6)
        tt = np.where(valid, t, tca)          # misses: the closest approach
        phi = np.arctan2(tt * dy - wy, tt * dx - wx) - c[:, 4:5]
        phi -= _TWO_PI * np.floor(phi * (1.0 / _TWO_PI))       # wrap to [0, 2 pi)
        ts.append(np.where(valid, t, np.inf))
        us.append(phi * r)
        cs_.append(np.where(valid, sq / r, 1.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            margin = np.where(tca > 1e-6, (r - np.sqrt(d2)) / tca, -np.inf)
    if cs.n_panels:
        p = cs.pan
        ex, ey = p[:, 2:3], p[:, 3:4]
        ln = np.hypot(ex, ey)
        den = dx * ey - dy * ex
        wx = p[:, 0:1] - cx
        wy = p[:, 1:2] - cy
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (wx * ey - wy * ex) / den
            s = (wx * dy - wy * dx) / den
        valid = (np.abs(den) > 1e-12) & (t > 1e-6) & (s >= 0.0) & (s <= 1.0)
        ts.append(np.where(valid, t, np.inf))
        us.append(np.where(valid, s, 0.0) * ln)
        cs_.append(np.where(valid, np.abs(den) / ln, 1.0))
    if not ts:
        e = np.empty((0, n))
        return _Hits(e, e, e, margin, tca)
    if len(ts) == 1:
        return _Hits(ts[0], us[0], cs_[0], margin, tca)
    return _Hits(np.concatenate(ts), np.concatenate(us), np.concatenate(cs_), margin, tca)


def _room_hits(cs: CompiledScene, cx: np.ndarray, cy: np.ndarray, dx: np.ndarray,
               dy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Wall surface id, distance, u and cos(incidence) where each ray leaves the room."""
    x0, x1, y0, y1, _ = cs.room_box
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(dx > 0, (x1 - cx) / dx, (x0 - cx) / dx)
        ty = np.where(dy > 0, (y1 - cy) / dy, (y0 - cy) / dy)
    tx = np.where(dx == 0, np.inf, tx)
    ty = np.where(dy == 0, np.inf, ty)
    use_x = tx <= ty
    t = np.where(use_x, tx, ty)
    w = cs.wall_ids
    sid = np.where(use_x, np.where(dx > 0, w[1], w[3]), np.where(dy > 0, w[2], w[0]))
    u = np.where(use_x, cy + t * dy - y0, cx + t * dx - x0)
    cos_inc = np.where(use_x, np.abs(dx), np.abs(dy))
    return sid, t, u, cos_inc


def _layer_tables(cs: CompiledScene, cx: np.ndarray, cy: np.ndarray, height_mm: float,
                  dx: np.ndarray, dy: np.ndarray, foot_az: np.ndarray | float,
                  foot_el: np.ndarray | float, max_object_layers: int, lod_bias: float,
                  hits: _Hits | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lookup tables for the layers along horizontal rays (one ray per image column).

    Layers are the nearest ``max_object_layers`` objects (nearest first), then the wall. A
    sample at ``tan(el)`` shows the first layer ``k`` with ``lo[k] <= tan(el) <= hi[k]``.
    Its radiance interpolates linearly along ``u`` (the direction images move in) from
    texel ``i0 = int(AC + B * tan(el))`` towards the next column with weight ``F``
    (``texels[i0].real + F * texels[i0].imag``); along ``v`` it is the nearest texel.
    ``prm`` has one more layer, the fallback: the ceiling (index 0) above the horizon;
    below it the caller puts the floor.

    Returns
    -------
    lo, hi : ndarray (n_layers, n)
    prm : ndarray (3, n, n_layers + 1), float64
        ``AC, B, F`` per ray and layer.
    """
    n = dx.shape[-1]
    if hits is None:
        hits = _object_hits(cs, cx, cy, dx, dy)
    pick = _nearest_objects(hits.t, max_object_layers)
    sid, t, u, cinc, z0, z1 = _layers(cs, hits, pick, _room_hits(cs, cx, cy, dx, dy))
    miss = t == np.inf
    tf = np.where(miss, 1.0, t)
    prm = _texel_params(cs, sid, tf, u, cinc, z0, height_mm, foot_az, foot_el, lod_bias)
    inv_t = 1.0 / tf
    lo = np.where(miss, np.inf, (z0 - height_mm) * inv_t)
    hi = np.where(miss, -np.inf, (z1 - height_mm) * inv_t)
    return lo, hi, prm


def _nearest_objects(t_o: np.ndarray, max_object_layers: int) -> np.ndarray:
    """Indices (m, n) of the nearest ``m = min(n_objects, max_object_layers)`` objects along
    each ray, nearest first, from the objects' hit distances ``t_o`` (n_objects, n)."""
    n_obj, n = t_o.shape
    m = min(n_obj, max_object_layers)
    if n_obj == 2 and m == 2:             # the paper's scene (pipe, fabric): one comparison
        swap = t_o[1] < t_o[0]
        return np.stack([swap, ~swap]).astype(np.intp)
    if n_obj > 1:
        if n_obj > m:
            pick = np.argpartition(t_o, m - 1, axis=0)[:m]
        else:
            pick = np.broadcast_to(np.arange(n_obj)[:, None], (n_obj, n))
        if m > 1:
            sub = t_o.ravel()[pick * n + np.arange(n)]
            pick = pick.ravel()[np.argsort(sub, axis=0) * n + np.arange(n)]
        return pick
    return np.zeros((m, n), np.intp)


def _layers(cs: CompiledScene, hits: _Hits, pick: np.ndarray,
            room: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
            ) -> tuple[np.ndarray, ...]:
    """Surface id, distance, u, cos(incidence), bottom and top height (each (m + 1, n)) of
    the layers: the objects ``pick`` (nearest first), then the wall (``room``, as
    :func:`_room_hits` returns it)."""
    m, n = pick.shape[0], hits.t.shape[-1]
    k = m + 1
    sid = np.empty((k, n), np.intp)
    t = np.empty((k, n))
    u = np.empty((k, n))
    cinc = np.empty((k, n))
    z0 = np.zeros((k, n))
    z1 = np.empty((k, n))
    if m:
        flat = pick * n + np.arange(n)
        sid[:m] = pick
        t[:m] = hits.t.ravel()[flat]
        u[:m] = hits.u.ravel()[flat]
        cinc[:m] = hits.c.ravel()[flat]
        if cs.n_panels:
            z0[:m] = cs.obj_z0[pick]
        z1[:m] = cs.obj_z1[pick]
    sid[m], t[m], u[m], cinc[m] = room
    z1[m] = cs.room_box[4]
    return sid, t, u, cinc, z0, z1


def _texel_params(cs: CompiledScene, sid: np.ndarray, tf: np.ndarray, u: np.ndarray,
                  cinc: np.ndarray, z0: np.ndarray, height_mm: float,
                  foot_az: np.ndarray | float, foot_el: np.ndarray | float,
                  lod_bias: float) -> np.ndarray:
    """``prm`` of :func:`_layer_tables` (3, n, n_layers + 1) for layers at (finite) distance
    ``tf``; the fallback layer's entries stay 0."""
    k, n = sid.shape
    # Mip level = floor(log2(footprint / texel)) (+ bias): texels no larger than the sample
    # footprint on the surface, so point samples are band-limited without extra blur.
    ratio = np.maximum(tf * foot_az / np.maximum(cinc, _MIN_COS_INC), tf * foot_el)
    ratio *= (2.0 ** lod_bias) / cs.texel0[sid]
    level = np.frexp(ratio)[1] - 1
    level = np.minimum(np.maximum(level, 0), cs.n_levels[sid] - 1)
    lp = cs.level_params[sid * cs.base.shape[1] + level]         # (k, n, 5)
    ncol = lp[..., 2] + 1.0
    # Continuous column coordinate (texel centres at integers) and its linear weights; a
    # wrapping surface (cylinder) has column 0 repeated after its last column.
    uf = u * lp[..., 3] - 0.5
    c0 = np.floor(uf)
    fu = uf - c0
    wrap = cs.wrap_u[sid]
    low = c0 < 0.0
    high = c0 >= ncol - 1.0
    c0 = np.where(low, np.where(wrap, ncol - 1.0, 0.0), np.minimum(c0, ncol - 1.0))
    fu = np.where((low | high) & ~wrap, 0.0, fu)
    inv_tv = lp[..., 4]
    prm = np.zeros((3, n, k + 1))            # ray-major, so per-ray gathers need no copy
    prm[0, :, :k] = (lp[..., 0] + c0 * lp[..., 1] + (height_mm - z0) * inv_tv).T
    prm[1, :, :k] = (tf * inv_tv).T
    prm[2, :, :k] = fu.T
    return prm


@dataclass(frozen=True)
class _FloorRows:
    """Static per-row floor lookup parameters for the sample rows below the horizon."""

    start: int               # first sample row below the horizon
    x0_mm: float             # floor texture origin
    y0_mm: float
    r_over_tu: np.ndarray    # (1, n) float32: ground range / texel_u
    r_over_tv: np.ndarray
    inv_tu: np.ndarray       # (1, n) float64
    inv_tv: np.ndarray
    base: np.ndarray         # (1, n) intp
    stride: np.ndarray


class PanoramicCamera:
    """Panoramic camera rendering directly to the working resolution.

    Parameters
    ----------
    n_rows, n_cols : int
        Output shape (default 36 x 180); rows span +38..-15 deg, columns 360 deg in
        :mod:`ttimpact_ros.core.geometry`'s layout (FRONT at column 134.5, LEFT at 89.5).
    height_mm : float
        Height of the optical centre above the floor (mm); 350 in the paper (Table 1).
    acceptance_fwhm_deg : float
        FWHM of the Gaussian acceptance angle (deg); 2.0 = the column pitch, as the optics
        front end's default (``config/lens.yaml``).
    oversample : (int, int)
        Supersamples per output pixel along (elevation, azimuth). The default (2, 3) spaces
        samples at 0.76 x 0.67 deg, under the acceptance sigma (0.85 deg), so the sampled
        Gaussian integral is accurate to well under 1 %.
    max_object_layers : int
        Objects (cylinders, panels) resolved per azimuth, nearest first; a ray that passes
        over all of them shows the wall behind. 2 covers the paper's set-up (pipe in front of
        fabric) exactly.
    truncate_sigma : float
        Gaussian weights beyond this many sigma are dropped.
    lod_bias : float
        Added to the log2 mip level (0: texels at most one sample footprint).
    antialias : bool
        Box-filter cylinder silhouettes over each sample's footprint (see
        ``_silhouette_rays``); without it a passing edge steps from frame to frame.

    Notes
    -----
    :meth:`render_batch` renders several poses in one vectorised pass, about 1.5x faster per
    frame than :meth:`render` (numpy's per-call overhead weighs on a single 36 x 180 frame);
    recordings use it, a closed loop uses :meth:`render`.
    """

    def __init__(self, n_rows: int = geometry.N_ROWS, n_cols: int = geometry.N_COLS, *,
                 height_mm: float = 350.0, acceptance_fwhm_deg: float = 2.0,
                 oversample: tuple[int, int] = (2, 3), max_object_layers: int = 2,
                 truncate_sigma: float = 3.5, lod_bias: float = 0.0,
                 antialias: bool = True) -> None:
        if n_rows < 2 or n_cols < 4:
            raise ValueError(f"camera needs at least 2 x 4 pixels, got {n_rows} x {n_cols}")
        if not acceptance_fwhm_deg > 0:
            raise ValueError(f"acceptance_fwhm_deg={acceptance_fwhm_deg} must be > 0")
        if min(oversample) < 1:
            raise ValueError(f"oversample={oversample} must be >= 1 along both axes")
        if not height_mm > 0:
            raise ValueError(f"height_mm={height_mm} must be > 0")
        if max_object_layers < 1:
            raise ValueError(f"max_object_layers={max_object_layers} must be >= 1")
        self.n_rows, self.n_cols = int(n_rows), int(n_cols)
        self.shape = (self.n_rows, self.n_cols)
        self.height_mm = float(height_mm)
        self.acceptance_fwhm_deg = float(acceptance_fwhm_deg)
        self.oversample = (int(oversample[0]), int(oversample[1]))
        self.max_object_layers = int(max_object_layers)
        self.lod_bias = float(lod_bias)
        self.antialias = bool(antialias)
        sigma = acceptance_fwhm_deg * FWHM_TO_SIGMA
        os_el, os_az = self.oversample

        # Sample elevations: os_el per row pitch, from the top of the field of view to its
        # bottom (the blur is truncated at the field of view, so nothing outside is needed).
        n_el = (self.n_rows - 1) * os_el + 1
        el_s = np.asarray(geometry.elevation_of_row(np.arange(n_el) / os_el, self.n_rows))
        d_el = (geometry.ELEVATION_TOP_DEG - geometry.ELEVATION_BOTTOM_DEG) / (n_el - 1)
        lo = np.clip(el_s - 0.5 * d_el, geometry.ELEVATION_BOTTOM_DEG, None)
        hi = np.clip(el_s + 0.5 * d_el, None, geometry.ELEVATION_TOP_DEG)
        el_out = np.asarray(geometry.elevation_of_row(np.arange(self.n_rows), self.n_rows))
        w_el = gaussian_cell_weights(el_out, lo, hi, sigma, truncate_sigma=None)
        w_el[np.abs(el_s[None, :] - el_out[:, None]) > truncate_sigma * sigma] = 0.0
        w_el /= w_el.sum(axis=1, keepdims=True)
        self._w_el_t = np.ascontiguousarray(w_el.T, dtype=np.float32)   # (n_el, n_rows)
        self._el_chunk = max(1, (4 * 65536) // (n_el * self.n_rows))
        self._n_el = n_el
        self.sample_elevation_deg = el_s
        tan_el = np.tan(np.radians(el_s))
        self._tan_el = tan_el                      # float64, decreasing
        self._neg_tan = -tan_el                    # increasing, for searchsorted
        self._foot_el = math.radians(d_el)
        below = np.nonzero(el_s < -1e-9)[0]
        self._floor_start = int(below[0]) if below.size else n_el

        # Sample azimuths: os_az per column, at sub-column coordinates; camera frame.
        n_az = self.n_cols * os_az
        c_s = (np.arange(n_az) + 0.5) / os_az - 0.5
        self.sample_azimuth_deg = np.asarray(geometry.azimuth_of_column(c_s, self.n_cols))
        self._az_rad = np.radians(self.sample_azimuth_deg)
        d_az = 360.0 / n_az
        self._foot_az = math.radians(d_az)
        # Azimuth weights, identical for every column: a circular convolution + decimation.
        k_az = max(1, int(math.ceil(truncate_sigma * sigma / d_az)))
        centre = (os_az - 1) / 2.0                 # sample offset of a column's centre
        offs = np.arange(-k_az, k_az + 1) + (os_az - 1) // 2 - centre
        w_az = ndtr((offs + 0.5) * d_az / sigma) - ndtr((offs - 0.5) * d_az / sigma)
        self._w_az = (w_az / w_az.sum()).astype(np.float32)
        self._k_az = k_az
        # Column c's tap t reads sample os*c + first + t - k, i.e. index os*c + first + t of
        # the axis padded (wrapped) by k on both sides.
        self._az_first = (os_az - 1) // 2
        self._n_az = n_az
        self._floor_cache: tuple[CompiledScene, _FloorRows] | None = None

    # ------------------------------------------------------------------ public
    @property
    def n_samples(self) -> int:
        """Ray samples per frame."""
        return self._n_el * self._n_az

    def render(self, scene: Scene | CompiledScene, pose: Pose2D, *,
               out: np.ndarray | None = None) -> np.ndarray:
        """Render one working image: radiance (relative units) through the acceptance blur.

        Parameters
        ----------
        scene : Scene or CompiledScene
        pose : Pose2D
            Camera position (mm) and heading (rad, REP-103: 0 = +x, positive to the left).
        out : ndarray, optional
            float32 ``(n_rows, n_cols)`` buffer to write into.

        Returns
        -------
        ndarray, float32, shape (n_rows, n_cols)
        """
        img = self.render_batch(scene, [pose])[0]
        if out is None:
            return img
        out[...] = img
        return out

    def render_batch(self, scene: Scene | CompiledScene, poses) -> np.ndarray:
        """Render several poses at once; returns float32 ``(len(poses), n_rows, n_cols)``."""
        cs = scene.compiled if isinstance(scene, Scene) else scene
        poses = list(poses)
        nb = len(poses)
        if nb == 0:
            return np.empty((0,) + self.shape, np.float32)
        n_az = self._n_az
        px = np.array([p.x_mm for p in poses], dtype=np.float64)
        py = np.array([p.y_mm for p in poses], dtype=np.float64)
        ph = np.array([p.heading_rad for p in poses], dtype=np.float64)
        az = (self._az_rad[None, :] + ph[:, None]).ravel()
        dx, dy = np.cos(az), np.sin(az)
        cx = np.repeat(px, n_az)
        cy = np.repeat(py, n_az)
        hits = _object_hits(cs, cx, cy, dx, dy)
        n = cx.shape[0]
        extra = self._silhouette_rays(cs, hits) if (self.antialias and cs.n_cylinders) else []
        if extra:
            # Render the toggled copies of the silhouette rays in the same pass.
            sel = np.concatenate([e[0] for e in extra])
            alt = _Hits(*(np.concatenate([getattr(hits, f)] + [getattr(e[1], f)
                                                               for e in extra], axis=1)
                          for f in ("t", "u", "c", "margin", "tca")))
            both = self._columns(cs, np.concatenate([cx, cx[sel]]),
                                 np.concatenate([cy, cy[sel]]), np.concatenate([dx, dx[sel]]),
                                 np.concatenate([dy, dy[sel]]), alt)
            samples = both[:n]
            start = n
            for edge, _, w, inside in extra:
                other = both[start:start + edge.size]
                start += edge.size
                prim = samples[edge]
                wc = w.astype(np.float32)[:, None]
                with_cyl = np.where(inside[:, None], prim, other)
                without = np.where(inside[:, None], other, prim)
                samples[edge] = wc * with_cyl + (1.0 - wc) * without
        else:
            samples = self._columns(cs, cx, cy, dx, dy, hits)
        return self._reduce(samples, nb)

    # ------------------------------------------------------------------ internals
    def _silhouette_rays(self, cs: CompiledScene, hits: _Hits) -> list:
        """Rays whose footprint straddles a cylinder's silhouette, with that cylinder toggled.

        A point sample switches abruptly from background to cylinder as a silhouette edge
        sweeps past it, which makes a moving edge step from frame to frame (temporal
        aliasing the EMD would read as motion noise). For the few rays whose azimuth
        footprint straddles a silhouette, the column is rendered again with that cylinder
        toggled (removed, or turned into a grazing hit at its silhouette) and the two are
        blended by the covered fraction -- the box-filtered (area) average for a straight
        vertical edge.

        Returns
        -------
        list of (ray indices, toggled hits, covered fraction, primary shows the cylinder)
        """
        cover = np.clip(0.5 + hits.margin / self._foot_az, 0.0, 1.0)
        out = []
        for i in range(cs.n_cylinders):
            edge = np.flatnonzero((cover[i] > 0.0) & (cover[i] < 1.0))
            if edge.size == 0:
                continue
            sub = hits.take(edge)
            w = cover[i, edge]
            inside = w >= 0.5                 # the primary render shows the cylinder
            sub.t[i] = np.where(inside, np.inf, sub.tca[i])
            sub.c[i] = np.where(inside, sub.c[i], _MIN_COS_INC)
            out.append((edge, sub, w, inside))
        return out

    def _columns(self, cs: CompiledScene, cx: np.ndarray, cy: np.ndarray, dx: np.ndarray,
                 dy: np.ndarray, hits: _Hits) -> np.ndarray:
        """Point samples of whole columns: rays (n,) -> radiance (n, n_el)."""
        n_el = self._n_el
        lo, hi, prm = _layer_tables(cs, cx, cy, self.height_mm, dx, dy, self._foot_az,
                                    self._foot_el, self.max_object_layers, self.lod_bias, hits)
        n_layers, n = lo.shape
        # Row ranges [a, b) of each layer in each column (tan(el) decreases down the rows).
        a = np.searchsorted(self._neg_tan, -hi, side="left")
        b = np.searchsorted(self._neg_tan, -lo, side="right")
        # Cut each column into segments at every range end; each segment shows one layer:
        # the first (nearest) whose range contains it, else the fallback (ceiling / floor).
        cuts = np.empty((n, 2 * n_layers + 2), np.intp)
        cuts[:, :n_layers] = a.T
        cuts[:, n_layers:2 * n_layers] = b.T
        cuts[:, -2] = 0
        cuts[:, -1] = n_el
        cuts.sort(axis=1)
        starts = cuts[:, :-1]
        seg_len = (cuts[:, 1:] - starts).ravel()
        at, bt = a.T, b.T
        outside = (starts < at[:, 0:1]) | (starts >= bt[:, 0:1])
        sel = outside.astype(np.intp)
        for k in range(1, n_layers):
            outside &= (starts < at[:, k:k + 1]) | (starts >= bt[:, k:k + 1])
            sel += outside
        gather = (sel + (n_layers + 1) * np.arange(n)[:, None]).ravel()
        # Expand per-segment parameters to samples; column-major: a column's rows in order.
        seg = prm.reshape(3, -1)[:, gather]
        i0 = np.repeat(seg[0], seg_len).reshape(n, n_el)
        i0 += np.repeat(seg[1], seg_len).reshape(n, n_el) * self._tan_el
        idx = i0.astype(np.intp)
        f0 = self._floor_start
        if f0 < n_el:
            on_floor = (sel == n_layers) & (starts >= f0)
            if on_floor.any():
                mask = np.repeat(on_floor.ravel(), seg_len).reshape(n, n_el)[:, f0:]
                np.copyto(idx[:, f0:], self._floor_index(cs, cx, cy, dx, dy), where=mask)
        frac = np.repeat(seg[2].astype(np.float32), seg_len).reshape(n, n_el)
        tex = cs.texels.take(idx, mode="clip")                    # (n, n_el) complex64
        frac *= tex.imag
        frac += tex.real
        return frac

    def _reduce(self, samples: np.ndarray, nb: int) -> np.ndarray:
        """Acceptance-angle blur and decimation of the samples to the output images.

        ``samples`` is ``(nb * n_az, n_el)`` (column-major frames). Elevation: a matrix
        product, in chunks small enough that OpenBLAS never starts threads for them
        (below its ``m * n * k`` threshold of 65536 x 4): on a loaded machine its spinning
        worker threads made a frame 3x slower. Azimuth: a circular convolution evaluated
        only at the output columns (strided slices of the wrapped sample axis).
        """
        n_az, n_rows = self._n_az, self.n_rows
        n = samples.shape[0]
        y = np.empty((n, n_rows), np.float32)
        step = self._el_chunk
        wt = self._w_el_t
        for i in range(0, n, step):
            np.matmul(samples[i:i + step], wt, out=y[i:i + step])
        y = y.reshape(nb, n_az, n_rows)
        k, os_az, first = self._k_az, self.oversample[1], self._az_first
        pad = np.concatenate([y[:, n_az - k:], y, y[:, :k]], axis=1)
        span = os_az * (self.n_cols - 1) + 1
        w = self._w_az
        acc = pad[:, first:first + span:os_az] * w[0]
        for t in range(1, 2 * k + 1):
            acc += pad[:, first + t:first + t + span:os_az] * w[t]
        return np.ascontiguousarray(acc.transpose(0, 2, 1))

    def _floor_rows(self, cs: CompiledScene) -> _FloorRows:
        cached = self._floor_cache
        if cached is not None and cached[0] is cs:
            return cached[1]
        f0 = self._floor_start
        el_b = np.radians(self.sample_elevation_deg[f0:])
        r = self.height_mm / np.tan(-el_b)
        # Footprint on the floor: tangential r * d_az, radial r * d_el / sin(-el).
        foot = np.maximum(r * self._foot_az, r * self._foot_el / np.sin(-el_b))
        s = cs.floor_id
        level = np.floor(np.log2(np.maximum(foot / cs.texel0[s], 1e-12)) + self.lod_bias)
        level = np.clip(level.astype(int), 0, cs.n_levels[s] - 1)
        tu = cs.texel_u[s, level]
        tv = cs.texel_v[s, level]

        def row(v: np.ndarray, dtype: type) -> np.ndarray:
            return np.asarray(v).astype(dtype)[None, :]
        rows = _FloorRows(f0, cs.room_box[0], cs.room_box[2], row(r / tu, np.float32),
                          row(r / tv, np.float32), row(1.0 / tu, np.float64),
                          row(1.0 / tv, np.float64), row(cs.base[s, level], np.intp),
                          row(cs.stride[s, level], np.intp))
        self._floor_cache = (cs, rows)        # one scene at a time (a recording)
        return rows

    def _floor_index(self, cs: CompiledScene, cx: np.ndarray, cy: np.ndarray, dx: np.ndarray,
                     dy: np.ndarray) -> np.ndarray:
        """Flat texture index of the floor for every column and sample row below the horizon.

        The floor's levels have a one-texel border, so indices shifted by +1 need no clamping
        (visible floor points lie inside the room).
        """
        fl = self._floor_rows(cs)
        ox = ((cx - fl.x0_mm)[:, None] * fl.inv_tu + 1.0).astype(np.float32)
        oy = ((cy - fl.y0_mm)[:, None] * fl.inv_tv + 1.0).astype(np.float32)
        ix = fl.r_over_tu * dx.astype(np.float32)[:, None]
        ix += ox
        iy = fl.r_over_tv * dy.astype(np.float32)[:, None]
        iy += oy
        idx = ix.astype(np.intp)
        idx *= fl.stride
        idx += iy.astype(np.int32)
        idx += fl.base
        return idx


class AnnularCamera:
    """Full-resolution raw annular frames through the lens model (optics path tests).

    Each raw pixel inside the annulus looks along the direction
    :meth:`ttimpact_ros.optics.lens.LensCalibration.pixel_directions` gives; pixels outside
    are black (0). Samples are point samples from mip levels matched to each pixel's angular
    footprint (the raw image is sharp: the acceptance-angle blur is the front end's job).

    Parameters
    ----------
    lens : LensCalibration, optional
        Default: the project calibration (``config/lens.yaml``).
    height_mm : float
        Height of the optical centre (mm).
    chunk : int
        Rays per vectorised batch (memory bound).
    """

    def __init__(self, lens=None, *, height_mm: float = 350.0, chunk: int = 1 << 16) -> None:
        self.lens = lens if lens is not None else LensCalibration.default()
        self.height_mm = float(height_mm)
        self.chunk = int(chunk)
        az, el = self.lens.pixel_directions()
        self.shape = az.shape
        valid = np.isfinite(az) & np.isfinite(el)
        self._valid = np.flatnonzero(valid)
        self._az = np.radians(az.ravel()[self._valid])
        self._el = el.ravel()[self._valid]
        self._tan = np.tan(np.radians(self._el)).astype(np.float32)
        # Angular footprint of a pixel: the larger of its extents in azimuth (on the sphere)
        # and elevation, from the local gradients of the direction maps.
        az_u = np.unwrap(np.radians(np.nan_to_num(az)), axis=1)
        dz_x = np.abs(np.gradient(az_u, axis=1)) * np.cos(np.radians(np.nan_to_num(el)))
        dz_y = np.abs(np.gradient(np.unwrap(np.radians(np.nan_to_num(az)), axis=0), axis=0))
        de = np.hypot(*np.gradient(np.radians(np.nan_to_num(el))))
        foot = np.maximum(np.hypot(dz_x, dz_y * np.cos(np.radians(np.nan_to_num(el)))), de)
        self._foot = np.clip(foot.ravel()[self._valid], 1e-5, 0.05)

    def render(self, scene: Scene | CompiledScene, pose: Pose2D) -> np.ndarray:
        """Raw annular radiance image, float32 ``(height, width)`` (0 outside the annulus)."""
        cs = scene.compiled if isinstance(scene, Scene) else scene
        out = np.zeros(self.shape[0] * self.shape[1], np.float32)
        vals = np.empty(self._valid.size, np.float32)
        for a in range(0, self._valid.size, self.chunk):
            sl = slice(a, a + self.chunk)
            vals[sl] = sample_directions(cs, pose, self.height_mm, self._az[sl], self._tan[sl],
                                         self._foot[sl])
        out[self._valid] = vals
        return out.reshape(self.shape)


def sample_directions(cs: CompiledScene, pose: Pose2D, height_mm: float, az_cam_rad: np.ndarray,
                      tan_el: np.ndarray, footprint_rad: np.ndarray | float, *,
                      lod_bias: float = 0.0) -> np.ndarray:
    """Point-sample scene radiance along arbitrary camera-frame directions.

    Parameters
    ----------
    cs : CompiledScene
    pose : Pose2D
    height_mm : float
        Camera height (mm).
    az_cam_rad : ndarray, shape (n,)
        Camera-frame azimuths (rad, REP-103).
    tan_el : ndarray, shape (n,)
        Tangent of the elevations.
    footprint_rad : float or ndarray
        Angular size of each sample (rad), for the mip level.

    Returns
    -------
    ndarray, float32, shape (n,)
    """
    az = np.asarray(az_cam_rad, dtype=np.float64) + pose.heading_rad
    dx, dy = np.cos(az), np.sin(az)
    tan_el = np.asarray(tan_el, dtype=np.float32)
    foot = np.asarray(footprint_rad, dtype=np.float64)
    n = az.shape[0]
    cx = np.full(n, pose.x_mm)
    cy = np.full(n, pose.y_mm)
    lo, hi, prm = _layer_tables(cs, cx, cy, height_mm, dx, dy, foot, foot,
                                max(cs.n_objects, 1), lod_bias)
    n_layers = lo.shape[0]
    te = tan_el.astype(np.float64)
    outside = (te < lo[0]) | (te > hi[0])
    sel = outside.astype(np.intp)
    for k in range(1, n_layers):
        outside &= (te < lo[k]) | (te > hi[k])
        sel += outside
    rays = np.arange(n)
    idx = (prm[0, rays, sel] + prm[1, rays, sel] * te).astype(np.intp)
    frac = prm[2, rays, sel].astype(np.float32)
    floor = (sel == n_layers) & (tan_el < 0)
    if np.any(floor):
        f = np.flatnonzero(floor)
        x0, _, y0, _, _ = cs.room_box
        s = cs.floor_id
        te = -tan_el[f].astype(np.float64)
        r = height_mm / te
        # Footprint on the floor: tangential r*foot, radial r*foot/sin(-el).
        fp = foot if foot.ndim == 0 else foot[f]
        sin_el = te / np.sqrt(1.0 + te * te)
        ratio = np.maximum(r * fp, r * fp / sin_el) / cs.texel0[s]
        level = np.clip(np.floor(np.log2(np.maximum(ratio, 1e-12)) + lod_bias).astype(int),
                        0, cs.n_levels[s] - 1)
        tu, tv = cs.texel_u[s, level], cs.texel_v[s, level]
        # +1: the floor's levels carry a one-texel border.
        ix = np.clip(np.floor((pose.x_mm - x0 + r * dx[f]) / tu).astype(np.intp) + 1, 0,
                     cs.cols[s, level] + 1)
        iy = np.clip(np.floor((pose.y_mm - y0 + r * dy[f]) / tv).astype(np.intp) + 1, 0,
                     cs.rows[s, level] + 1)
        idx[f] = cs.base[s, level] + ix * cs.stride[s, level] + iy
        frac[f] = 0.0
    tex = cs.texels.take(idx, mode="clip")
    return tex.real + frac * tex.imag
