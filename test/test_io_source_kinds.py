"""The table of frame-source kinds: every entry is a complete kind, and detection, opening,
``KINDS`` and the error messages are all routed by the table (a new kind is one module plus
one entry)."""
from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pytest

import ttimpact_ros.io.sources as sources_pkg
from ttimpact_ros.io.bag import BagWriter
from ttimpact_ros.io.recording import RecordingWriter
from ttimpact_ros.io.sources import (KINDS, SOURCE_KIND, SOURCE_KINDS, FrameSource, SourceInfo,
                                     SourceKind, detect_kind, open_source, source_kinds)


def _keyword_options(cls: type) -> set[str]:
    params = inspect.signature(cls.__init__).parameters.values()
    return {p.name for p in params if p.kind is inspect.Parameter.KEYWORD_ONLY}


@pytest.mark.parametrize("entry", SOURCE_KINDS, ids=lambda k: k.name)
def test_every_entry_is_a_complete_kind(entry: SourceKind) -> None:
    assert isinstance(entry.cls, type) and issubclass(entry.cls, FrameSource)
    assert not inspect.isabstract(entry.cls)
    # The table's options are exactly what the class takes, so none is silently dropped.
    assert set(entry.options) == _keyword_options(entry.cls)
    assert entry.what
    assert all(e.startswith(".") and e == e.lower() for e in entry.extensions)
    assert not (entry.spec_only and (entry.extensions or entry.sniff or entry.claims))
    if entry.directory is not None:
        assert entry.sniff is not None         # directories are recognised by content only


def test_names_extensions_and_docs_come_from_one_table() -> None:
    names = [k.name for k in SOURCE_KINDS]
    assert tuple(names) == KINDS and len(set(names)) == len(names)
    assert list(SOURCE_KIND) == names
    exts = [e for k in SOURCE_KINDS for e in k.extensions]
    assert len(exts) == len(set(exts))             # no extension claimed twice
    doc = sources_pkg.__doc__
    for k in SOURCE_KINDS:                          # the package docstring documents the table
        assert f"\n{k.name} " in doc, k.name
        for e in k.extensions:
            assert e in doc, (k.name, e)
        for o in k.options if not k.spec_only else ():
            assert o in doc, (k.name, o)
    assert sources_pkg.VIDEO_EXTENSIONS == SOURCE_KIND["video"].extensions


@pytest.mark.parametrize("entry", [k for k in SOURCE_KINDS if k.extensions],
                         ids=lambda k: k.name)
def test_detect_routes_every_extension_by_the_table(tmp_path: Path, entry: SourceKind
                                                    ) -> None:
    for ext in entry.extensions:
        p = tmp_path / f"input{ext.upper()}"        # extensions match case-insensitively
        p.write_bytes(b"no magic here")
        assert detect_kind(p) == entry.name, ext


def test_detect_by_content_and_by_options(tmp_path: Path) -> None:
    RecordingWriter(tmp_path / "rec.mp4", 2, 2).close()          # magic beats the extension
    assert detect_kind(tmp_path / "rec.mp4") == "binary"
    with BagWriter(tmp_path / "run.avi", storage="sqlite3") as w:  # a bag directory
        w.write_image("/cam", 1.0, np.zeros((2, 2), np.uint16))
    assert detect_kind(tmp_path / "run.avi") == "bag"
    (tmp_path / "plain.avi").mkdir()
    with pytest.raises(ValueError, match="directory is not a rosbag2 bag"):
        detect_kind(tmp_path / "plain.avi")
    (tmp_path / "dump.xyz").write_bytes(b"\0" * 8)
    with pytest.raises(ValueError, match="unknown input kind"):
        detect_kind(tmp_path / "dump.xyz")
    assert detect_kind(tmp_path / "dump.xyz", width=2) == "raw"
    with pytest.raises(FileNotFoundError):
        detect_kind(tmp_path / "missing.ttrec")


class _Probe(FrameSource):
    """A kind that records what it was opened with."""

    opened: list[tuple[str, dict[str, Any]]] = []

    def __init__(self, path: str, *, level: int = 0) -> None:
        super().__init__()
        _Probe.opened.append((path, {"level": level}))
        self._info = SourceInfo(kind="probe", path=path, width=1, height=1, encoding="mono8",
                                bit_depth=8, fps=1.0, frames=1, duration_s=0.0)

    def _iter(self) -> Iterator[tuple[float, np.ndarray]]:
        yield 0.0, np.zeros((1, 1), np.uint8)


def test_a_new_kind_is_one_table_entry(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                       ) -> None:
    probe = SourceKind("probe", _Probe, ("level",), "a probe file",
                       extensions=frozenset({".probe"}))
    monkeypatch.setattr(source_kinds, "SOURCE_KINDS", SOURCE_KINDS + (probe,))
    _Probe.opened.clear()
    p = tmp_path / "x.probe"
    p.write_bytes(b"")
    assert detect_kind(p) == "probe"
    # Options of other kinds are dropped, None values too; the entry's own are passed on.
    src = open_source(p, level=3, width=5, topic="/cam", fps=None)
    assert isinstance(src, _Probe) and _Probe.opened[-1] == (str(p), {"level": 3})
    open_source(f"probe:{tmp_path / 'elsewhere'}")                 # the prefix forces it
    assert _Probe.opened[-1][0] == str(tmp_path / "elsewhere")
    (tmp_path / "x.weird").write_bytes(b"")
    with pytest.raises(ValueError, match=r"a video or a probe file, or prefix .*probe:"):
        open_source(tmp_path / "x.weird")
    with pytest.raises(ValueError, match=r"one of binary, raw, bag, video, sim, probe"):
        open_source(p, kind="nope")


@pytest.mark.parametrize("entry", SOURCE_KINDS, ids=lambda k: k.name)
def test_open_routes_each_kind_to_its_class(monkeypatch: pytest.MonkeyPatch, entry: SourceKind
                                            ) -> None:
    got: list[tuple[str, dict[str, Any]]] = []

    def fake_open(self: SourceKind, spec: str, options: dict[str, Any]) -> FrameSource:
        got.append((self.name, {k: v for k, v in options.items() if k in self.options}))
        return _Probe(spec)

    monkeypatch.setattr(SourceKind, "open", fake_open)
    every = {o: 1 for k in SOURCE_KINDS for o in k.options}
    open_source(f"{entry.name}:anything", **every)
    assert got == [(entry.name, {o: 1 for o in entry.options})]
