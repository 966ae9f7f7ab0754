"""One frame-source interface over recordings, raw dumps, bags, video and the simulator.

Every source yields ``(timestamp_s, frame)`` with the frame in its native dtype (uint16 for
12/16-bit data, uint8, float32) and describes itself with :class:`SourceInfo`
(``width, height, encoding, bit_depth, fps, frames`` ...). :func:`to_float01` turns a native
frame into the linear [0, 1] float32 intensities the pipeline consumes; for the full-size
raw frames prefer passing :func:`intensity_scale` to the optics front end, which applies it to
the small output for free (both are :mod:`ttimpact_ros.core.intensity`'s, re-exported here).

:func:`open_source` chooses the kind from a spec or the path, by the table of kinds
(:data:`SOURCE_KINDS` in :mod:`.source_kinds`):

========  ==========================================================  =====================
kind      path / spec                                                 options
========  ==========================================================  =====================
binary    file starting with the recording magic (``.ttrec``)          ``strict``
raw       headerless dump (``.raw .bin .dat``, or any file with       ``width, height,
          ``width=``)                                                 dtype, fps,
                                                                      bit_depth, offset``
bag       rosbag2 directory, ``.db3`` or ``.mcap``                    ``topic, bit_depth``
video     ``.mp4 .avi .mkv .mov .webm .m4v .mpg .mpeg .wmv``          ``fps``
sim       ``sim`` or ``sim:NAME`` (see :mod:`.sim_source`)            simulator options
========  ==========================================================  =====================

A ``kind:`` prefix (``raw:/data/dump.bin``, ``bag:/data/run1``) forces the kind. Detection
asks each kind's content test first (a recording's magic, a bag directory), then the
extensions, then a kind that takes an unrecognised file given the options (``width=``: raw).

Modules: :mod:`.frame_source` (:class:`FrameSource`, :class:`SourceInfo`), one per kind --
:mod:`.binary_source`, :mod:`.raw_source`, :mod:`.bag_source`, :mod:`.video_source`,
:mod:`.sim_source` -- and :mod:`.source_kinds` (the table, :func:`open_source`,
:func:`detect_kind`). A new kind is its module plus one :class:`SourceKind` entry.
"""
from ttimpact_ros.core.intensity import DEFAULT_MONO16_BITS, intensity_scale, to_float01
from ttimpact_ros.io.sources.bag_source import BagSource
from ttimpact_ros.io.sources.binary_source import RecordingSource
from ttimpact_ros.io.sources.frame_source import FrameSource, SourceInfo, with_warnings
from ttimpact_ros.io.sources.raw_source import RawSource
from ttimpact_ros.io.sources.sim_source import SimSource
from ttimpact_ros.io.sources.source_kinds import (KINDS, SOURCE_KIND, SOURCE_KINDS, SourceKind,
                                                  detect_kind, open_source)
from ttimpact_ros.io.sources.video_source import VideoSource

#: File extensions per kind (from the table; kept for callers of the former module).
RECORDING_EXTENSIONS: frozenset[str] = SOURCE_KIND["binary"].extensions
RAW_EXTENSIONS: frozenset[str] = SOURCE_KIND["raw"].extensions
BAG_EXTENSIONS: frozenset[str] = SOURCE_KIND["bag"].extensions
VIDEO_EXTENSIONS: frozenset[str] = SOURCE_KIND["video"].extensions

__all__ = ["BAG_EXTENSIONS", "DEFAULT_MONO16_BITS", "KINDS", "RAW_EXTENSIONS",
           "RECORDING_EXTENSIONS", "SOURCE_KIND", "SOURCE_KINDS", "VIDEO_EXTENSIONS",
           "BagSource", "FrameSource", "RawSource", "RecordingSource", "SimSource",
           "SourceInfo", "SourceKind", "VideoSource", "detect_kind", "intensity_scale",
           "open_source", "to_float01", "with_warnings"]
