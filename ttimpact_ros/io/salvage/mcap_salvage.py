"""The complete messages of a damaged MCAP file, read record by record.

:func:`scan_mcap` walks the data section from the magic on, without the summary or footer (a
recording cut short has neither): schema, channel and message records outside chunks, and
the records inside each chunk. A chunk cut short is decompressed as far as its data goes
(zstd, lz4 or none) and its complete records are read; a chunk whose checksum fails is read
anyway, each message being checked when it is deserialised. The walk stops where the record
framing is lost (a record longer than the file).
"""
from __future__ import annotations

import os
import struct
from binascii import crc32
from pathlib import Path
from typing import Callable, Iterator

_MCAP_MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_DATA_END = (
    0x02, 0x03, 0x04, 0x05, 0x06, 0x0F)
#: Bytes before a message record's data: channel id (u16), sequence (u32), log and publish
#: times (u64 each).
_MESSAGE_HEADER = 22

#: ``(topic, message type, log time ns, raw CDR)`` of one message.
Message = tuple[str, str, int, bytes]


class _McapState:
    """Schemas and channels seen so far in one MCAP file, and where damage is reported."""

    def __init__(self, path: Path, report: Callable[[str], None]) -> None:
        self.path, self.report = path, report
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, tuple[str, str]] = {}
        self.unknown_channels: set[int] = set()

    def record(self, op: int, body: bytes) -> Iterator[Message]:
        """Interpret one complete schema / channel / message record (others are ignored)."""
        if op == _OP_SCHEMA:
            sid, = struct.unpack_from("<H", body, 0)
            self.schemas[sid] = _string(body, 2)[0]
        elif op == _OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", body, 0)
            topic, _ = _string(body, 4)
            self.channels[cid] = (topic, self.schemas.get(sid, ""))
        elif op == _OP_MESSAGE:
            if len(body) < _MESSAGE_HEADER:
                self.report(f"{self.path}: a message record of {len(body)} bytes; skipped")
                return
            cid, _seq, log_time = struct.unpack_from("<HIQ", body, 0)
            ch = self.channels.get(cid)
            if ch is None:
                if cid not in self.unknown_channels:
                    self.unknown_channels.add(cid)
                    self.report(f"{self.path}: messages of channel {cid}, whose definition "
                                "is lost; skipped")
                return
            yield ch[0], ch[1], int(log_time), bytes(body[_MESSAGE_HEADER:])


def _string(buf: bytes, off: int) -> tuple[str, int]:
    """An MCAP string (u32 length, UTF-8) at ``off``: (text, offset after it)."""
    n, = struct.unpack_from("<I", buf, off)
    end = off + 4 + n
    if end > len(buf):
        raise struct.error("string runs past its record")
    return bytes(buf[off + 4:end]).decode("utf-8", "replace"), end


def scan_mcap(path: Path, report: Callable[[str], None]) -> Iterator[Message]:
    """Every complete message of an MCAP file, in file order, up to the first damage that
    loses the record framing (a truncated file ends there; the summary after the data is not
    needed). ``report`` gets one line per problem.

    Raises
    ------
    OSError
        The file cannot be opened or read.
    """
    state = _McapState(path, report)
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if f.read(8) != _MCAP_MAGIC:
            report(f"{path}: not an MCAP file (bad magic)")
            return
        pos = 8
        while True:
            head = f.read(9)
            if len(head) < 9:
                report(f"{path}: ends at byte {size} without the MCAP footer (recording cut "
                       "short)" if not head else
                       f"{path}: truncated inside a record header at byte {pos}")
                return
            op = head[0]
            length, = struct.unpack_from("<Q", head, 1)
            if op in (_OP_FOOTER, _OP_DATA_END):
                return
            avail = size - pos - 9
            if op == _OP_CHUNK:
                body = f.read(min(length, avail))
                yield from _chunk(body, length, pos, state)
                if length > avail:
                    return
            elif length > avail:
                report(f"{path}: truncated at byte {size} inside the record at byte {pos} "
                       f"({avail} of {length} bytes); it is lost")
                return
            else:
                body = f.read(length)
                if op in (_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE):
                    try:
                        yield from state.record(op, body)
                    except (struct.error, UnicodeDecodeError) as exc:
                        report(f"{path}: a malformed record at byte {pos} ({exc}); skipped")
            pos += 9 + length


def _chunk(body: bytes, length: int, pos: int, state: _McapState) -> Iterator[Message]:
    """The messages of the chunk record at byte ``pos`` (``body``: its first bytes, all
    ``length`` of them unless the file ends inside it)."""
    where = f"{state.path}: chunk at byte {pos}"
    try:
        _t0, _t1, _usize, crc = struct.unpack_from("<QQQI", body, 0)
        compression, off = _string(body, 28)
        csize, = struct.unpack_from("<Q", body, off)
    except (struct.error, UnicodeDecodeError):
        state.report(f"{where}: truncated inside its header; its messages are lost")
        return
    data = body[off + 8:off + 8 + csize]
    complete = len(data) == csize and len(body) == length
    try:
        content = _decompress_partial(compression, data)
    except Exception as exc:  # noqa: BLE001 - any decoder error: this chunk is lost
        state.report(f"{where}: cannot be decompressed ({exc}); its messages are lost")
        return
    if not complete:
        state.report(f"{where}: truncated ({len(data)} of {csize} bytes); the messages it "
                     "holds complete are read")
    elif crc and crc32(content) != crc:
        state.report(f"{where}: fails its checksum (corrupt data); its messages are read and "
                     "each is checked as it is decoded")
    yield from _chunk_records(content, state, where)


def _decompress_partial(compression: str, data: bytes) -> bytes:
    """As much of a chunk's content as ``data`` (possibly cut short) decompresses to: the
    streaming decompressors return what the data they have holds."""
    if compression == "":
        return data
    if compression == "zstd":
        try:  # the standard library's from Python 3.14, else the backport rosbags uses
            from compression import zstd  # type: ignore  # lazy: optional dependency (zstd)
        except ImportError:
            from backports import zstd  # type: ignore  # lazy: optional dependency (zstd)
        return zstd.ZstdDecompressor().decompress(data)
    if compression == "lz4":
        from lz4.frame import LZ4FrameDecompressor  # lazy: optional dependency (lz4)

        return LZ4FrameDecompressor().decompress(data)
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _chunk_records(buf: bytes, state: _McapState, where: str) -> Iterator[Message]:
    """The messages of a chunk's (possibly truncated) content; an incomplete last record is
    reported and dropped."""
    mv = memoryview(buf)
    pos, n_buf = 0, len(buf)
    while pos < n_buf:
        if n_buf - pos < 9:
            state.report(f"{where}: ends inside a record header; the rest is lost")
            return
        op = buf[pos]
        size, = struct.unpack_from("<Q", buf, pos + 1)
        if size > n_buf - pos - 9:
            state.report(f"{where}: the record at offset {pos} is incomplete ({n_buf - pos - 9} "
                         f"of {size} bytes); it and the rest are lost")
            return
        try:
            yield from state.record(op, mv[pos + 9:pos + 9 + size])
        except (struct.error, UnicodeDecodeError) as exc:
            state.report(f"{where}: a malformed record at offset {pos} ({exc}); skipped")
        pos += 9 + size
