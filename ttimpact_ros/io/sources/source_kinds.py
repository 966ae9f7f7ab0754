"""The table of frame-source kinds, and the factory and detection that read it.

Every kind is one :class:`SourceKind` entry of :data:`SOURCE_KINDS`: its name, its class,
the options its class takes, the file extensions it claims and how else it is recognised.
:func:`open_source`, :func:`detect_kind`, :data:`KINDS` and the error messages are all derived
from the table, so a new kind is its module plus one entry here.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

from ttimpact_ros.io.bag import is_bag_directory
from ttimpact_ros.io.recording import is_recording
from ttimpact_ros.io.sources.bag_source import BagSource
from ttimpact_ros.io.sources.binary_source import RecordingSource
from ttimpact_ros.io.sources.frame_source import FrameSource
from ttimpact_ros.io.sources.raw_source import RawSource
from ttimpact_ros.io.sources.sim_source import SimSource
from ttimpact_ros.io.sources.video_source import VideoSource


@dataclass(frozen=True)
class SourceKind:
    """One kind of frame source.

    Attributes
    ----------
    name : str
        The kind (``--kind``, the ``kind:`` prefix of a spec, ``SourceInfo.kind``).
    cls : type of FrameSource
        Opened as ``cls(path_or_spec, **options)``.
    options : tuple of str
        The keyword options of ``cls`` that :func:`open_source` passes on (others are
        dropped, so one set of command-line options serves every kind).
    what : str
        The input in words, for error messages (``"a bag"``).
    extensions : frozenset of str
        Lower-case file extensions (with the dot) that select this kind.
    sniff : callable, optional
        ``sniff(path) -> bool``: recognises the input by its content (a file's magic, a
        directory's layout); asked before extensions, for existing paths.
    directory : str, optional
        What a directory of this kind is, when the kind reads directories (named when a
        directory is none of them).
    claims : callable, optional
        ``claims(options) -> bool``: takes a file nothing else recognised, given these
        options (a raw dump, once its width is given).
    spec_only : bool
        Named by a spec only (``sim``, ``sim:NAME``), never detected from a path.
    """

    name: str
    cls: type[FrameSource]
    options: tuple[str, ...]
    what: str
    extensions: frozenset[str] = frozenset()
    sniff: Callable[[Path], bool] | None = None
    directory: str | None = None
    claims: Callable[[Mapping[str, Any]], bool] | None = None
    spec_only: bool = False

    def open(self, path_or_spec: str, options: Mapping[str, Any]) -> FrameSource:
        """``cls(path_or_spec, **options)`` with the options this kind takes."""
        return self.cls(path_or_spec, **{k: v for k, v in options.items() if k in self.options})


def _width_given(options: Mapping[str, Any]) -> bool:
    return options.get("width") is not None


#: The kinds, in detection order (content sniffs are asked in this order).
SOURCE_KINDS: tuple[SourceKind, ...] = (
    SourceKind("binary", RecordingSource, ("strict",), "a recording",
               extensions=frozenset({".ttrec"}), sniff=is_recording),
    SourceKind("raw", RawSource, ("width", "height", "dtype", "fps", "bit_depth", "offset"),
               "a raw dump with width/height", extensions=frozenset({".raw", ".bin", ".dat"}),
               claims=_width_given),
    SourceKind("bag", BagSource, ("topic", "bit_depth"), "a bag",
               extensions=frozenset({".db3", ".mcap"}), sniff=is_bag_directory,
               directory="rosbag2 bag (no metadata.yaml)"),
    SourceKind("video", VideoSource, ("fps",), "a video",
               extensions=frozenset({".mp4", ".avi", ".mkv", ".mov", ".webm", ".m4v", ".mpg",
                                     ".mpeg", ".wmv"})),
    SourceKind("sim", SimSource, ("simulation", "stream", "background", "distance_mm",
                                  "velocity_mm_s", "entry", "decimated", "duration_s", "raw",
                                  "noise", "seed", "fps", "frames", "bit_depth"),
               "the simulator", spec_only=True),
)
#: Kind name -> entry, and the names in table order (for ``--kind`` choices).
SOURCE_KIND: dict[str, SourceKind] = {k.name: k for k in SOURCE_KINDS}
KINDS: tuple[str, ...] = tuple(SOURCE_KIND)

# The functions below read SOURCE_KINDS itself (never the two derived names above), so the
# table is the only thing a new kind -- or a test -- has to change.


def _path_kinds() -> list[SourceKind]:
    return [k for k in SOURCE_KINDS if not k.spec_only]


def _split_kind(spec: str) -> tuple[SourceKind | None, str]:
    for k in SOURCE_KINDS:
        if spec == k.name:
            return k, ""
        if spec.startswith(k.name + ":"):
            # "C:\..." style paths are not a concern here; a kind prefix is a known word.
            return k, spec[len(k.name) + 1:]
    return None, spec


def _unknown_kind_message(path: str | Path, ext: str) -> str:
    words = [k.what for k in _path_kinds()]
    listed = ", ".join(words[:-1]) + " or " + words[-1] if len(words) > 1 else words[0]
    prefixes = ", ".join(k.name + ":" for k in SOURCE_KINDS)
    return (f"{path}: unknown input kind (extension {ext or 'none'!r}); use {listed}, or "
            f"prefix the path with one of {prefixes}")


def detect_kind(path: str | Path, **opts: Any) -> str:
    """The source kind of a path, from :data:`SOURCE_KINDS`.

    Content first (each kind's ``sniff``, in table order: a recording's magic, a bag
    directory), then the extension, then a kind that ``claims`` the file given ``opts``
    (``width=`` makes an unknown file a raw dump). Directories are recognised by content only.

    Raises
    ------
    FileNotFoundError
        The path does not exist.
    ValueError
        No kind recognises it (the message lists the kinds and the ``kind:`` prefixes).
    """
    p = Path(path)
    kinds = _path_kinds()
    if p.is_dir():
        for k in kinds:
            if k.directory is not None and k.sniff is not None and k.sniff(p):
                return k.name
        names = " or a ".join(k.directory for k in kinds if k.directory is not None)
        raise ValueError(f"{path}: directory is not a {names}")
    if not p.exists():
        raise FileNotFoundError(f"{path}: no such file or directory")
    for k in kinds:
        if k.sniff is not None and k.sniff(p):
            return k.name
    ext = p.suffix.lower()
    for k in kinds:
        if ext in k.extensions:
            return k.name
    for k in kinds:
        if k.claims is not None and k.claims(opts):
            return k.name
    raise ValueError(_unknown_kind_message(path, ext))


def open_source(path_or_spec: str | Path, kind: str | None = None, **opts: Any
                ) -> FrameSource:
    """Open any frame source.

    Parameters
    ----------
    path_or_spec : str or Path
        A path, or ``kind:path`` / ``sim[:NAME]``. The prefix is taken as a kind unless the
        whole string is an existing path.
    kind : str, optional
        Force the kind (see :data:`KINDS`).
    **opts
        Options of that kind's source (``None`` values are dropped, so command-line
        defaults can be passed straight through; options of other kinds are ignored).

    Raises
    ------
    ValueError, OSError
        Unknown kind, unreadable input, bad options (one-line messages).
    """
    opts = {k: v for k, v in opts.items() if v is not None}
    spec = str(path_or_spec)
    pre, rest = _split_kind(spec)
    if pre is not None and (pre.spec_only or not Path(spec).exists()):
        kind = kind or pre.name
        spec = rest
    if kind is None:
        kind = detect_kind(spec, **opts)
    entry = next((k for k in SOURCE_KINDS if k.name == kind), None)
    if entry is None:
        raise ValueError(f"unknown source kind {kind!r} (one of "
                         f"{', '.join(k.name for k in SOURCE_KINDS)})")
    return entry.open(spec, opts)
