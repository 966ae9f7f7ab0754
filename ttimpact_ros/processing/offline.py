"""Offline processing: recorded frames -> the processor node's estimates, without ROS.

:class:`OfflineProcessor` is the per-frame logic of ``processor_node``
(:mod:`ttimpact_ros.nodes.processor_node`) as a plain object: the same parameters (the node's
defaults per algorithm, overridden from the same ROS parameter file), the same input
conversion (mono8 / mono16 with ``mono16_bits`` / 32FC1; 36 x 180 working images, panoramas
resampled, annular frames unwrapped with the lens calibration), the same frame-interval
rules (first frame after a (re)start at ``nominal_rate_hz``; a repeated stamp or a small step
back rejects the frame; a jump beyond ``max_frame_gap_s`` restarts the pipeline), the same
calibration and estimate rules (:mod:`.estimation`) -- it *is* the node's code
(:mod:`.frame_processor`). A test runs the real node on the same frames and requires identical
messages.

:func:`process_source` runs a frame source through it and writes ``/tti/estimate``
(``ttimpact_msgs/msg/TimeToImpactArray``) and ``/tti/lptc`` (``sensor_msgs/msg/Image``
32FC1) into a new rosbag2 bag (sqlite3 or MCAP) and optionally a CSV, built in a hidden
directory beside the target and renamed into place only when complete. What the source skipped
(damaged bag messages, a truncated chunk) is reported in the summary; a source from which no
frame at all could be read is an error, and nothing is written.

Rotation compensation (``rotation_source`` ``odom`` or ``auto``, or the former
``yaw_compensation``): the node integrates the yaw rates of the
odometry it has received when an image arrives (:class:`~.yaw.YawIntegrator`); offline the
odometry is handed over as a whole (:meth:`OfflineProcessor.set_odometry`, e.g. from the same
bag: :func:`ttimpact_ros.io.bag.read_yaw_rates`) and each frame sees the samples stamped up to
its own stamp -- what the node sees when odometry arrives no later than the image -- and gets
the node's yaw (:class:`~.yaw.FrameYaw`). A frame the odometry does not cover (older than
``max_odom_age_s``) keeps the previous frame's yaw: processed uncompensated and counted
(``uncompensated``), as in the node.
"""
from __future__ import annotations

import csv
import os
import shutil
import tempfile
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from ttimpact_ros.io.bag import BagWriter, bag_path_and_storage, stamp_of_seconds
from ttimpact_ros.io.topics import DEFAULT_FRAME_ID, ESTIMATE_TOPIC, LPTC_TOPIC, absolute
from ttimpact_ros.io.typestore import typestore
from ttimpact_ros.processing.frame_processor import FrameProcessor, FrameRejected, FrameResult
from ttimpact_ros.processing.processor_schema import processor_values, rotation_sources
from ttimpact_ros.processing.yaw import FrameYaw, YawIntegrator

__all__ = ["BAG_ESTIMATE_TOPIC", "BAG_LPTC_TOPIC", "OfflineProcessor", "ProcessSummary",
           "Rejected", "iter_estimates", "process_source"]

#: The bag topics: the processor node's outputs under the root namespace.
BAG_ESTIMATE_TOPIC = absolute(ESTIMATE_TOPIC)
BAG_LPTC_TOPIC = absolute(LPTC_TOPIC)
ESTIMATE_TYPE = "ttimpact_msgs/msg/TimeToImpactArray"
IMAGE_TYPE = "sensor_msgs/msg/Image"


class OfflineProcessor(FrameProcessor):
    """The processor node's frame -> estimate logic (:class:`.FrameProcessor`, the very code
    the node runs) with the node's bookkeeping: a rejected
    frame is returned as :class:`Rejected` and counted instead of raised.

    Parameters
    ----------
    values : mapping, optional
        Processor parameters (as in the node's parameter file); completed by
        :func:`processor_values`.
    algorithm : int, optional
        Shortcut for ``values["algorithm"]``.
    """

    def __init__(self, values: Mapping[str, Any] | None = None, *,
                 algorithm: int | None = None) -> None:
        super().__init__(processor_values(values, algorithm=algorithm))
        self.processed = 0
        self.rejected: Counter[str] = Counter()
        self.last_rejection: Rejected | None = None
        #: ``yaw_compensation``: the integrator and the odometry samples not yet handed to it
        self.yaw: YawIntegrator | None = None
        self._odometry: list[tuple[float, float]] = []
        self.odometry_rejected = 0
        self.uncompensated = 0
        sources = rotation_sources(self.values)
        if sources == ("imu",):
            raise ValueError("offline processing takes the rotation from odometry only: "
                             "rotation_source 'imu' needs processor_node ('odom' or 'auto' "
                             "read the odometry)")
        if "odom" in sources:
            self.yaw = YawIntegrator(max_age_s=float(self.values["max_odom_age_s"]))
            self._frame_yaw = FrameYaw({"odom": self.yaw})

    def set_odometry(self, stamps_s: Iterable[float], yaw_rates_rad_s: Iterable[float]) -> None:
        """The odometry of the whole stream for ``yaw_compensation``: yaw-rate samples (REP-103,
        rad/s) at their stamps, in any order; non-finite ones are dropped and counted
        (``odometry_rejected``). ``ValueError`` when the processor does not compensate."""
        if self.yaw is None:
            raise ValueError("set_odometry: yaw_compensation is off")
        samples = []
        for t, w in zip(stamps_s, yaw_rates_rad_s):
            if np.isfinite(t) and np.isfinite(w):
                samples.append((float(t), float(w)))
            else:
                self.odometry_rejected += 1
        self._odometry = sorted(samples, reverse=True)     # popped from the end: oldest first

    def _yaw_at(self, stamp_s: float) -> float | None:
        if self.yaw is None:
            return None
        pending = self._odometry
        while pending and pending[-1][0] <= stamp_s:
            self.yaw.add(*pending.pop())
        reading = self._frame_yaw.at(stamp_s)
        if reading.source is None:
            self.uncompensated += 1
        return reading.yaw_rad

    def process(self, stamp_s: float, frame: np.ndarray, *,  # type: ignore[override]
                stages: bool = False) -> FrameResult | Rejected:
        """Process one native frame stamped ``stamp_s`` (s): its estimates, or why it was
        rejected (the node's reasons; the stream state is then unchanged). With
        ``yaw_compensation`` the yaw of :meth:`set_odometry`'s samples at the stamp goes
        with it (module docstring)."""
        try:
            yaw = self._yaw_at(float(stamp_s)) if np.isfinite(stamp_s) else None
            res = super().process(stamp_s, frame, stages=stages, yaw_rad=yaw)
        except FrameRejected as r:
            self.rejected[r.reason] += 1
            self.last_rejection = Rejected(r.reason, r.detail)
            return self.last_rejection
        self.processed += 1
        return res


@dataclass(frozen=True)
class Rejected:
    """A frame that was not processed: the node's diagnostics reason and detail."""

    reason: str
    detail: str


# --------------------------------------------------------------------------------------------
# a whole source -> bag (+ CSV)
# --------------------------------------------------------------------------------------------
CSV_COLUMNS = ("stamp_s", "receptive_field", "time_to_impact_s", "motion_energy",
               "confidence", "level")


@dataclass
class ProcessSummary:
    """What :func:`process_source` did."""

    path: Path
    storage: str
    frames_in: int = 0
    processed: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    handled: dict[str, int] = field(default_factory=dict)
    skipped_by_source: int = 0
    source_reports: list[str] = field(default_factory=list)
    clipped: int = 0
    csv: Path | None = None
    #: ``yaw_compensation``: frames the odometry did not cover (None: not compensating)
    uncompensated: int | None = None


def _estimate_msg(types: Any, stamp_s: float, frame_id: str, res: FrameResult) -> Any:
    Header, Time = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    TTI = types["ttimpact_msgs/msg/TimeToImpact"]
    Arr = types[ESTIMATE_TYPE]
    sec, nsec = stamp_of_seconds(stamp_s)
    ests = [TTI(receptive_field=e["receptive_field"], azimuth_deg=float(e["azimuth_deg"]),
                elevation_deg=float(e["elevation_deg"]),
                time_to_impact_s=float(e["time_to_impact_s"]),
                motion_energy=float(e["motion_energy"]), confidence=float(e["confidence"]),
                level=int(e["level"]), flow_direction_deg=float(e["flow_direction_deg"]),
                direction_agreement=float(e["direction_agreement"]))
            for e in res.estimates]
    return Arr(header=Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame_id),
               estimates=ests)


def _output_paths(out: str | os.PathLike[str], storage: str | None,
                  csv_path: str | os.PathLike[str] | None,
                  overwrite: bool) -> tuple[Path, str, Path | None]:
    """(bag path, storage, CSV path or None), refusing existing ones unless ``overwrite``."""
    target, storage = bag_path_and_storage(out, storage)
    if target.exists() and not overwrite:
        raise FileExistsError(f"{target}: exists already; not overwriting (use --overwrite)")
    csv_target = Path(csv_path) if csv_path is not None else None
    if csv_target is not None and csv_target.exists() and not overwrite:
        raise FileExistsError(f"{csv_target}: exists already; not overwriting")
    return target, storage, csv_target


def _write_result(writer: BagWriter, types: Any, rows: Any, res: FrameResult, lptc: bool,
                  frame_id: str) -> None:
    """One processed frame's estimate (and LPTC image, CSV rows) into the outputs."""
    ns = _ns(res.stamp_s)
    writer.write(BAG_ESTIMATE_TOPIC, _estimate_msg(types, res.stamp_s, frame_id, res), ns)
    if lptc:
        msg = writer.image_msg(res.stamp_s, res.lptc, encoding="32FC1", frame_id=frame_id)
        writer.write(BAG_LPTC_TOPIC, msg, ns)
    if rows is not None:
        for e in res.estimates:
            rows.writerow([repr(res.stamp_s), e["receptive_field"],
                           repr(float(np.float32(e["time_to_impact_s"]))),
                           repr(float(np.float32(e["motion_energy"]))),
                           repr(float(np.float32(e["confidence"]))), e["level"]])


def _write_partial(source: Any, proc: OfflineProcessor, bag: Path, storage: str,
                   csv_file_path: Path | None, summary: ProcessSummary, *, lptc: bool,
                   frame_id: str, max_frames: int | None,
                   progress: Callable[[int], None] | None) -> None:
    """Process ``source`` into the bag at ``bag`` (and the CSV at ``csv_file_path``),
    counting the input frames in ``summary``; the files are closed once the frames end."""
    writer = BagWriter(bag, storage=storage, typestore=typestore())
    types = writer.typestore.types
    writer.add_topic(BAG_ESTIMATE_TOPIC, ESTIMATE_TYPE)
    if lptc:
        writer.add_topic(BAG_LPTC_TOPIC, IMAGE_TYPE)
    rows = None
    csv_file = None
    if csv_file_path is not None:
        csv_file = open(csv_file_path, "w", newline="")
        rows = csv.writer(csv_file)
        rows.writerow(CSV_COLUMNS)
    try:
        for t, frame in source:
            if max_frames is not None and summary.frames_in >= max_frames:
                break
            summary.frames_in += 1
            res = proc.process(t, frame)
            if progress is not None:
                progress(1)
            if isinstance(res, Rejected):
                continue
            _write_result(writer, types, rows, res, lptc, frame_id)
    finally:
        writer.close()
        if csv_file is not None:
            csv_file.close()


def _count(summary: ProcessSummary, proc: OfflineProcessor, source: Any) -> None:
    """The processor's and the source's counts into ``summary``."""
    summary.processed = proc.processed
    summary.rejected = dict(proc.rejected)
    summary.handled = dict(proc.handled)
    summary.clipped = proc.clipped
    if getattr(proc, "yaw", None) is not None:
        summary.uncompensated = proc.uncompensated
    summary.source_reports = list(getattr(source, "skipped", []) or [])
    summary.skipped_by_source = len(summary.source_reports)


def process_source(source: Any, out: str | os.PathLike[str], *,
                   processor: OfflineProcessor | None = None, storage: str | None = None,
                   csv_path: str | os.PathLike[str] | None = None, lptc: bool = True,
                   frame_id: str = DEFAULT_FRAME_ID, max_frames: int | None = None,
                   progress: Callable[[int], None] | None = None,
                   overwrite: bool = False) -> ProcessSummary:
    """Run a frame source through :class:`OfflineProcessor` into a new bag (and CSV).

    Parameters
    ----------
    source : FrameSource or iterable of (timestamp_s, native frame)
    out : path
        Bag directory to create (``NAME.mcap`` / ``NAME.db3`` choose the storage, as
        :class:`ttimpact_ros.io.bag.BagWriter`). Written to a hidden sibling directory and
        renamed into place when complete; on any error (or Ctrl-C) nothing is left at
        ``out``.
    processor : OfflineProcessor, optional
        Default: the node's defaults for algorithm 4.
    storage : {"sqlite3", "mcap"}, optional
    csv_path : path, optional
        Also write one CSV row per frame and receptive field (:data:`CSV_COLUMNS`), likewise
        atomically.
    lptc : bool
        Write ``/tti/lptc`` (the node's ``publish_lptc``).
    frame_id : str
        ``header.frame_id`` of the outputs (frame sources do not carry one).
    max_frames : int, optional
        Stop after this many input frames.
    progress : callable, optional
        Called with 1 per input frame.
    overwrite : bool
        Replace an existing ``out`` (only once the new bag is complete).

    Raises
    ------
    ValueError
        No frame could be read from ``source`` (nothing is written).
    """
    proc = processor if processor is not None else OfflineProcessor()
    target, storage, csv_target = _output_paths(out, storage, csv_path, overwrite)
    target.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{target.name}.partial-", dir=target.parent))
    summary = ProcessSummary(path=target, storage=storage, csv=csv_target)
    try:
        _write_partial(source, proc, work / target.name, storage,
                       work / "estimates.csv" if csv_target is not None else None, summary,
                       lptc=lptc, frame_id=frame_id, max_frames=max_frames, progress=progress)
        if summary.frames_in == 0:
            reports = list(getattr(source, "skipped", []) or [])
            raise ValueError("no frame could be read from the source" +
                             (f" ({len(reports)} skipped, first: {reports[0]})" if reports
                              else ""))
        # complete: move into place (CSV first, so a visible bag implies a finished CSV)
        if csv_target is not None:
            os.replace(work / "estimates.csv", csv_target)
        if target.exists():
            shutil.rmtree(target) if target.is_dir() else target.unlink()
        os.replace(work / target.name, target)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    _count(summary, proc, source)
    return summary


def _ns(stamp_s: float) -> int:
    sec, nsec = stamp_of_seconds(stamp_s)
    return sec * 1_000_000_000 + nsec


def iter_estimates(bag: str | os.PathLike[str]) -> Iterable[tuple[int, Any]]:
    """``(bag time ns, TimeToImpactArray)`` of a bag written by :func:`process_source`."""
    from rosbags.highlevel import AnyReader  # lazy: rosbags' reader stack, only for reading back


    with AnyReader([Path(bag)], default_typestore=typestore()) as reader:
        conns = [c for c in reader.connections if c.topic == BAG_ESTIMATE_TOPIC]
        for conn, t, raw in reader.messages(connections=conns):
            yield t, reader.deserialize(raw, conn.msgtype)
