"""rosbag2 bags (sqlite3 and MCAP) through the ``rosbags`` library: opening and describing a
bag, and a writer that is generic over message types.

Reading: :func:`open_bag_reader` opens a bag (one-line :class:`BagError` when it cannot),
:func:`bag_topics` lists its topics, :func:`is_bag_directory` recognises one. The frame
source over one ``sensor_msgs/msg/Image`` topic is
:class:`ttimpact_ros.io.sources.BagSource` (``kind='bag'``).

Damaged bags: rosbags refuses a bag whose recording was cut short (no ``metadata.yaml``, an
MCAP file without its footer, a truncated last chunk, a ``.db3`` shorter than its header says)
and stops at the first unreadable region. :class:`SalvagedBag` then reads the storage files
directly -- MCAP records and chunks, SQLite table b-tree pages -- and yields every message that
is complete, with one-line reports (:attr:`SalvagedBag.damage`) of what it could not read. It
only reads; the bag is never modified.

Writing: :class:`BagWriter` writes any message type of its typestore (ROS 2 Jazzy by
default); extra ``.msg`` definitions (e.g. ``ttimpact_msgs/msg/TimeToImpact``) are
registered with ``get_types_from_msg``. :meth:`BagWriter.write_image` is the Image helper.
Stamps are kept in integer nanoseconds inside the bag; through float seconds they survive to
within 0.25 us at epoch times (float64 resolution).
"""
from __future__ import annotations

import math
import os
import struct
from binascii import crc32
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping

import numpy as np
import yaml

from ttimpact_ros.io.image_codec import array_to_image_fields

IMAGE_TYPE = "sensor_msgs/msg/Image"
STORAGES: tuple[str, ...] = ("sqlite3", "mcap")


class BagError(ValueError):
    """A bag cannot be read or written as asked (one-line message)."""


def one_line(exc: BaseException) -> str:
    """The first line of an exception's message (rosbags' can span many)."""
    text = " ".join(str(a) for a in exc.args) if exc.args else type(exc).__name__
    return text.splitlines()[0] if text else type(exc).__name__


def stamp_of_seconds(t: float) -> tuple[int, int]:
    """``(sec, nanosec)`` of a time in seconds (nanosecond rounding, carry handled)."""
    if not math.isfinite(t):
        raise ValueError(f"timestamp {t!r} is not finite")
    if not -9e9 < t < 9e9:     # int64 nanoseconds end in year 2262
        raise ValueError(f"timestamp {t!r} s is out of the range of ROS stamps")
    ns = int(round(t * 1e9))
    sec, nsec = divmod(ns, 1_000_000_000)
    return int(sec), int(nsec)


def seconds_of_stamp(stamp: Any) -> float:
    """Seconds of a ``builtin_interfaces/Time`` (``sec``, ``nanosec``)."""
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


def _default_typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore  # lazy: start-up time (rosbags)

    return get_typestore(Stores.ROS2_JAZZY)


def register_msg_definitions(typestore: Any, definitions: Mapping[str, str]) -> Any:
    """Register ``{'pkg/msg/Name': '<.msg text>'}`` in a rosbags typestore; returns it."""
    from rosbags.typesys import get_types_from_msg  # lazy: start-up time (rosbags)

    types: dict[str, Any] = {}
    for name, text in definitions.items():
        types.update(get_types_from_msg(text, name))
    typestore.register(types)
    return typestore


def bag_path_and_storage(path: str | Path, storage: str | None = None) -> tuple[Path, str]:
    """Where a bag goes and in which storage: ``run.mcap`` -> directory ``run``, MCAP;
    ``run.db3`` -> ``run``, sqlite3; anything else is the directory itself (``storage``
    default sqlite3)."""
    p = Path(path)
    ext = p.suffix.lower()
    if ext in (".mcap", ".db3"):
        implied = "mcap" if ext == ".mcap" else "sqlite3"
        if storage is not None and storage != implied:
            raise BagError(f"{path}: extension says {implied} but storage {storage!r} was "
                           f"asked for")
        return p.with_suffix(""), implied
    storage = storage or "sqlite3"
    if storage not in STORAGES:
        raise BagError(f"bag storage {storage!r} is not one of {', '.join(STORAGES)}")
    return p, storage


class BagWriter:
    """Write messages of any type into a new rosbag2 bag.

    Parameters
    ----------
    path : str or Path
        Bag directory to create (must not exist). ``NAME.mcap`` / ``NAME.db3`` create the
        directory ``NAME`` with that storage.
    storage : {"sqlite3", "mcap"}, optional
        Storage plugin (default from the extension, else sqlite3).
    typestore : rosbags Typestore, optional
        Types to serialise with (default ROS 2 Jazzy).
    msg_definitions : mapping, optional
        Extra ``{'pkg/msg/Name': '<.msg text>'}`` registered in the typestore.

    Examples
    --------
    >>> with BagWriter(tmp / "run", storage="mcap") as w:          # doctest: +SKIP
    ...     w.write_image("/camera/image_raw", 12.5, frame)
    ...     w.write("/tti/estimate", msg, 12.5)       # msg built with w.typestore.types[...]
    """

    def __init__(self, path: str | Path, *, storage: str | None = None,
                 typestore: Any = None, msg_definitions: Mapping[str, str] | None = None
                 ) -> None:
        # lazy: start-up time (rosbags' writer stack, ~0.3 s, only when a bag is written)
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.rosbag2.errors import WriterError

        self.path, self.storage = bag_path_and_storage(path, storage)
        self.typestore = typestore if typestore is not None else _default_typestore()
        if msg_definitions:
            register_msg_definitions(self.typestore, msg_definitions)
        plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
        try:
            self._writer = Writer(self.path, version=Writer.VERSION_LATEST,
                                  storage_plugin=plugin)
            self._writer.open()
        except (WriterError, OSError) as exc:
            raise BagError(f"{self.path}: cannot create bag: {one_line(exc)}") from None
        self._conns: dict[str, tuple[Any, str]] = {}
        self.counts: dict[str, int] = {}

    def add_topic(self, topic: str, msgtype: str) -> Any:
        """Declare a topic of a message type (``'sensor_msgs/msg/Image'``) once."""
        have = self._conns.get(topic)
        if have is not None:
            if have[1] != msgtype:
                raise BagError(f"topic '{topic}' already has type {have[1]}, not {msgtype}")
            return have[0]
        if msgtype not in self.typestore.types:
            raise BagError(f"message type {msgtype} is not in the typestore; register its "
                           f".msg text with msg_definitions=")
        conn = self._writer.add_connection(topic, msgtype, typestore=self.typestore)
        self._conns[topic] = (conn, msgtype)
        self.counts[topic] = 0
        return conn

    def write(self, topic: str, msg: Any, timestamp: float | int, *,
              msgtype: str | None = None) -> None:
        """Serialise and write one message.

        ``timestamp`` is the bag's receive time: float seconds, or int nanoseconds. The
        message type is ``msgtype``, else the topic's, else ``msg.__msgtype__``.
        """
        if topic in self._conns:
            conn, mtype = self._conns[topic]
        else:
            mtype = msgtype or getattr(msg, "__msgtype__", None)
            if mtype is None:
                raise BagError(f"topic '{topic}': give msgtype= for the first message")
            conn = self.add_topic(topic, mtype)
        if isinstance(timestamp, (int, np.integer)):
            ns = int(timestamp)
        else:
            sec, nsec = stamp_of_seconds(float(timestamp))
            ns = sec * 10**9 + nsec
        data = self.typestore.serialize_cdr(msg, mtype)
        self._writer.write(conn, int(ns), data)
        self.counts[topic] += 1

    def image_msg(self, timestamp_s: float, frame: np.ndarray, *, encoding: str | None = None,
                  frame_id: str = "camera_optical_frame") -> Any:
        """A rosbags sensor_msgs/msg/Image of ``frame`` stamped ``timestamp_s``."""
        types = self.typestore.types
        Image, Header, Time = (types["sensor_msgs/msg/Image"], types["std_msgs/msg/Header"],
                               types["builtin_interfaces/msg/Time"])
        sec, nsec = stamp_of_seconds(timestamp_s)
        fields = array_to_image_fields(frame, encoding)
        return Image(header=Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame_id),
                     **fields)

    def write_image(self, topic: str, timestamp_s: float, frame: np.ndarray, *,
                    encoding: str | None = None,
                    frame_id: str = "camera_optical_frame") -> None:
        """Write ``frame`` as a sensor_msgs/Image stamped ``timestamp_s`` (header stamp and
        bag time alike)."""
        self.add_topic(topic, IMAGE_TYPE)
        msg = self.image_msg(timestamp_s, frame, encoding=encoding, frame_id=frame_id)
        sec, nsec = msg.header.stamp.sec, msg.header.stamp.nanosec
        self.write(topic, msg, int(sec) * 10**9 + int(nsec))

    def close(self) -> None:
        w, self._writer = getattr(self, "_writer", None), None
        if w is not None:
            w.close()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def is_bag_directory(path: str | Path) -> bool:
    """True for a directory holding a rosbag2 bag (``metadata.yaml``, or its storage files)."""
    p = Path(path)
    return p.is_dir() and ((p / "metadata.yaml").is_file() or any(p.glob("*.db3"))
                           or any(p.glob("*.mcap")))


def open_bag_reader(path: str | Path, *, salvage: bool = True) -> Any:
    """An open rosbags ``AnyReader`` of a bag (directory, ``.db3`` or ``.mcap``); when rosbags
    cannot open it and ``salvage`` is set, a :class:`SalvagedBag` holding at least one
    readable message (its ``damage`` says what was lost).

    Raises
    ------
    FileNotFoundError
        No such path.
    BagError
        Not a readable bag (one-line message, whatever rosbags' storage layer raised).
    """
    # lazy: start-up time (rosbags' reader stack, ~0.3 s, only when a bag is read)
    from rosbags.highlevel import AnyReader
    from rosbags.highlevel.anyreader import AnyReaderError

    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{path}: no such bag")
    try:
        reader = AnyReader([p], default_typestore=_default_typestore())
        reader.open()
    except Exception as exc:  # rosbags' storage layers raise assorted types on corrupt files
        known = isinstance(exc, (AnyReaderError, OSError, KeyError, ValueError))
        why = one_line(exc) if known else f"{type(exc).__name__}: {one_line(exc)}"
        error = BagError(f"{path}: not a readable rosbag2 bag: {why}")
        if salvage:
            try:
                bag = SalvagedBag(p, reason=why)
            except BagError:
                raise error from None
            if bag.message_count:
                return bag
            bag.close()
        raise error from None
    return reader


def bag_topics(reader: Any) -> dict[str, dict[str, Any]]:
    """``{topic: {"type": msgtype, "count": n}}`` of an open AnyReader."""
    out: dict[str, dict[str, Any]] = {}
    for c in reader.connections:
        d = out.setdefault(c.topic, {"type": c.msgtype, "count": 0})
        d["count"] += int(c.msgcount)
    return dict(sorted(out.items()))


ODOMETRY_TYPE = "nav_msgs/msg/Odometry"


def read_yaw_rates(path: str | Path, topic: str) -> tuple[list[float], list[float], list[str]]:
    """``(stamps s, yaw rates rad/s, reports)`` of the ``nav_msgs/Odometry`` messages on
    ``topic`` of a bag, in bag order: each message's header stamp (its bag time when the
    stamp is zero) and ``twist.twist.angular.z`` -- what the processor's
    ``yaw_compensation`` integrates. A topic given without its leading ``/`` (or with it)
    matches either spelling. A message that does not deserialise is skipped and reported.

    Raises :class:`BagError` when the topic is missing, of another type or empty."""
    reader = open_bag_reader(path)
    try:
        topics = bag_topics(reader)
        want = {topic, "/" + topic.lstrip("/"), topic.lstrip("/")}
        found = [t for t in topics if t in want]
        if not found:
            odoms = [t for t, d in topics.items() if d["type"] == ODOMETRY_TYPE]
            raise BagError(f"{path}: no odometry topic '{topic}' (topics: "
                           f"{', '.join(topics) or 'none'}"
                           + (f"; odometry on {', '.join(odoms)}: set odom_topic" if odoms
                              else "") + ")")
        name = found[0]
        if topics[name]["type"] != ODOMETRY_TYPE:
            raise BagError(f"{path}: topic '{name}' is {topics[name]['type']}, not "
                           f"{ODOMETRY_TYPE}")
        conns = [c for c in reader.connections if c.topic == name]
        stamps: list[float] = []
        rates: list[float] = []
        reports: list[str] = []
        for conn, t_ns, raw in reader.messages(connections=conns):
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:  # noqa: BLE001 - rosbags raises assorted types
                reports.append(f"{path}: topic '{name}': cannot deserialise the message at "
                               f"{t_ns} ns: {one_line(exc)}; skipped")
                continue
            st = msg.header.stamp
            stamps.append(seconds_of_stamp(st) if (st.sec or st.nanosec) else t_ns / 1e9)
            rates.append(float(msg.twist.twist.angular.z))
        if not stamps:
            raise BagError(f"{path}: odometry topic '{name}' holds no readable message")
        return stamps, rates, reports
    finally:
        reader.close()


# --------------------------------------------------------------------------------------------
# salvage: the readable part of a damaged bag, straight from its storage files
# --------------------------------------------------------------------------------------------
#: A damage report callback: one line per problem.
Report = Callable[[str], None]


@dataclass(frozen=True)
class SalvagedConnection:
    """A topic of a salvaged bag (the attributes of a rosbags ``Connection`` it is read
    through): ``msgcount`` counts its complete, readable messages."""

    id: int
    topic: str
    msgtype: str
    msgcount: int


class SalvagedBag:
    """The complete messages of a damaged rosbag2 bag, read directly from its storage files
    (``.mcap`` records and chunks, ``.db3`` SQLite table b-trees), in storage order.

    Offers the part of rosbags' ``AnyReader`` interface the bag frame source uses:
    :attr:`connections`, :attr:`start_time`, :attr:`end_time`, :meth:`messages`,
    :meth:`deserialize`, :meth:`close`. :attr:`damage` lists, one line each, what could not be
    read (truncated chunk or record, missing pages, checksum mismatch, unreadable file), with
    ``reason`` -- why rosbags refused the bag -- first.

    Reading happens twice: once here to count and report, once per :meth:`messages` call;
    nothing is held in memory but one MCAP chunk or SQLite page chain at a time.
    """

    def __init__(self, path: str | Path, *, reason: str = "") -> None:
        self.path = Path(path)
        self.files = storage_files(self.path)
        if not self.files:
            raise BagError(f"{path}: no .db3 or .mcap storage file to salvage")
        self.damage: list[str] = [f"{self.path}: {reason}" if reason else
                                  f"{self.path}: salvaged"]
        self.typestore = _default_typestore()
        counts: dict[tuple[str, str], int] = {}
        t_min, t_max = None, None
        for topic, msgtype, t, _raw in self._scan(self.damage.append):
            key = (topic, msgtype)
            counts[key] = counts.get(key, 0) + 1
            t_min = t if t_min is None else min(t_min, t)
            t_max = t if t_max is None else max(t_max, t)
        self.connections = [SalvagedConnection(i + 1, topic, msgtype, n)
                            for i, ((topic, msgtype), n) in enumerate(counts.items())]
        self.message_count = sum(counts.values())
        self.start_time = int(t_min) if t_min is not None else 0
        self.end_time = int(t_max) + 1 if t_max is not None else 0

    def _scan(self, report: Report | None) -> Iterator[tuple[str, str, int, bytes]]:
        rep = report or (lambda _line: None)
        for f in self.files:
            try:
                if f.suffix == ".mcap":
                    yield from _scan_mcap(f, rep)
                else:
                    yield from _scan_sqlite(f, rep)
            except OSError as exc:
                rep(f"{f}: cannot be read: {exc.strerror or exc}")

    def messages(self, connections: Iterable[Any] | None = None
                 ) -> Iterator[tuple[SalvagedConnection, int, bytes]]:
        """``(connection, time ns, raw CDR)`` of the readable messages, in storage order;
        ``connections``: any objects with ``topic`` and ``msgtype`` (a rosbags reader's too)."""
        by_key = {(c.topic, c.msgtype): c for c in self.connections}
        wanted = None if connections is None else {(c.topic, c.msgtype) for c in connections}
        for topic, msgtype, t, raw in self._scan(None):
            key = (topic, msgtype)
            if wanted is None or key in wanted:
                yield by_key[key], t, raw

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        return self.typestore.deserialize_cdr(raw, msgtype)

    def close(self) -> None:
        """Nothing stays open between reads."""

    def __enter__(self) -> "SalvagedBag":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def storage_files(path: Path) -> list[Path]:
    """The storage files of a bag: a ``.db3`` / ``.mcap`` file itself, or those of a bag
    directory (``metadata.yaml``'s order when it is readable, else sorted by name; the
    recorder writes ``metadata.yaml`` last, so a recording cut short has none)."""
    if path.is_file():
        return [path] if path.suffix in (".db3", ".mcap") else []
    if not path.is_dir():
        return []
    found = sorted(p for p in path.iterdir() if p.suffix in (".db3", ".mcap") and p.is_file())
    try:
        meta = yaml.safe_load((path / "metadata.yaml").read_text())
        listed = [path / r for r in meta["rosbag2_bagfile_information"]["relative_file_paths"]]
    except Exception:  # noqa: BLE001 - absent or damaged: fall back to the directory
        return found
    return [p for p in listed if p in found] + [p for p in found if p not in listed]


# -- MCAP -------------------------------------------------------------------------------------
_MCAP_MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_DATA_END = (
    0x02, 0x03, 0x04, 0x05, 0x06, 0x0F)


class _McapState:
    """Schemas and channels seen so far in one MCAP file."""

    def __init__(self, path: Path, report: Report) -> None:
        self.path, self.report = path, report
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, tuple[str, str]] = {}
        self.unknown_channels: set[int] = set()

    def record(self, op: int, body: bytes) -> Iterator[tuple[str, str, int, bytes]]:
        """Interpret one complete schema / channel / message record."""
        if op == _OP_SCHEMA:
            sid, = struct.unpack_from("<H", body, 0)
            self.schemas[sid] = _mcap_string(body, 2)[0]
        elif op == _OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", body, 0)
            topic, _ = _mcap_string(body, 4)
            self.channels[cid] = (topic, self.schemas.get(sid, ""))
        elif op == _OP_MESSAGE:
            if len(body) < 22:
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
            yield ch[0], ch[1], int(log_time), bytes(body[22:])


def _mcap_string(buf: bytes, off: int) -> tuple[str, int]:
    n, = struct.unpack_from("<I", buf, off)
    end = off + 4 + n
    if end > len(buf):
        raise struct.error("string runs past its record")
    return bytes(buf[off + 4:end]).decode("utf-8", "replace"), end


def _mcap_records(buf: bytes, state: _McapState, where: str
                  ) -> Iterator[tuple[str, str, int, bytes]]:
    """The records of a chunk's (possibly truncated) content; an incomplete last record is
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


def _decompress_partial(compression: str, data: bytes) -> bytes:
    """As much of a chunk's content as ``data`` (possibly cut short) decompresses to."""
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


def _scan_mcap(path: Path, report: Report) -> Iterator[tuple[str, str, int, bytes]]:
    """Every complete message of an MCAP file, in file order, up to the first damage that
    loses the record framing (a truncated file ends there; the summary after the data is not
    needed)."""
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
                yield from _mcap_chunk(body, length, pos, state)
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


def _mcap_chunk(body: bytes, length: int, pos: int, state: _McapState
                ) -> Iterator[tuple[str, str, int, bytes]]:
    where = f"{state.path}: chunk at byte {pos}"
    try:
        _t0, _t1, usize, crc = struct.unpack_from("<QQQI", body, 0)
        compression, off = _mcap_string(body, 28)
        csize, = struct.unpack_from("<Q", body, off)
    except (struct.error, UnicodeDecodeError):
        state.report(f"{where}: truncated inside its header; its messages are lost")
        return
    data = body[off + 8:off + 8 + csize]
    complete = len(data) == csize and len(body) == length
    try:
        content = _decompress_partial(compression, data)
    except Exception as exc:  # noqa: BLE001 - any decoder error: this chunk is lost
        state.report(f"{where}: cannot be decompressed ({one_line(exc)}); its messages are "
                     "lost")
        return
    if not complete:
        state.report(f"{where}: truncated ({len(data)} of {csize} bytes); the messages it "
                     "holds complete are read")
    elif crc and crc32(content) != crc:
        state.report(f"{where}: fails its checksum (corrupt data); its messages are read and "
                     "each is checked as it is decoded")
    yield from _mcap_records(content, state, where)


# -- SQLite (.db3) ----------------------------------------------------------------------------
_SQLITE_MAGIC = b"SQLite format 3\x00"


def _varint(buf: bytes, off: int) -> tuple[int, int]:
    """SQLite varint at ``off``: (value, offset after it)."""
    v = 0
    for i in range(8):
        b = buf[off + i]
        v = (v << 7) | (b & 0x7F)
        if b < 0x80:
            return v, off + i + 1
    return (v << 8) | buf[off + 8], off + 9


def _record(payload: bytes) -> list[Any]:
    """The column values of an SQLite record (integers, floats, text, blobs, None)."""
    hsize, off = _varint(payload, 0)
    types = []
    while off < hsize:
        t, off = _varint(payload, off)
        types.append(t)
    out: list[Any] = []
    pos = hsize
    sizes = {1: 1, 2: 2, 3: 3, 4: 4, 5: 6, 6: 8}
    for t in types:
        if t == 0:
            out.append(None)
        elif t in sizes:
            n = sizes[t]
            out.append(int.from_bytes(payload[pos:pos + n], "big", signed=True))
            pos += n
        elif t == 7:
            out.append(struct.unpack_from(">d", payload, pos)[0])
            pos += 8
        elif t in (8, 9):
            out.append(t - 8)
        elif t >= 12:
            n = (t - 12) // 2
            raw = bytes(payload[pos:pos + n])
            if len(raw) != n:
                raise ValueError("record runs past its payload")
            out.append(raw if t % 2 == 0 else raw.decode("utf-8", "replace"))
            pos += n
        else:
            raise ValueError(f"reserved serial type {t}")
    return out


class _SqliteFile:
    """Read-only page access to an SQLite file and its table b-trees, tolerant of missing
    (truncated) and malformed pages."""

    def __init__(self, path: Path, report: Report) -> None:
        self.path, self.report = path, report
        self.f = open(path, "rb")
        head = self.f.read(100)
        if len(head) < 100 or head[:16] != _SQLITE_MAGIC:
            self.f.close()
            raise BagError(f"{path}: not an SQLite database (bad header)")
        ps, = struct.unpack_from(">H", head, 16)
        self.page_size = 65536 if ps == 1 else ps
        self.usable = self.page_size - head[20]
        self.n_pages = os.fstat(self.f.fileno()).st_size // self.page_size
        self.header_pages, = struct.unpack_from(">I", head, 28)
        self.missing: set[int] = set()
        self.bad: set[int] = set()
        self.incomplete_rows = 0

    def page(self, n: int) -> bytes | None:
        if n < 1 or n > self.n_pages:
            self.missing.add(n)
            return None
        self.f.seek((n - 1) * self.page_size)
        return self.f.read(self.page_size)

    def _payload(self, page: bytes, off: int) -> tuple[int, bytes | None]:
        """(rowid, record payload or None if an overflow page is missing) of a leaf cell."""
        size, off = _varint(page, off)
        rowid, off = _varint(page, off)
        u = self.usable
        x = u - 35
        if size <= x:
            return rowid, page[off:off + size]
        m = ((u - 12) * 32 // 255) - 23
        k = m + ((size - m) % (u - 4))
        local = k if k <= x else m
        parts = [page[off:off + local]]
        have = local
        nxt, = struct.unpack_from(">I", page, off + local)
        seen: set[int] = set()
        while have < size:
            if nxt in seen:
                return rowid, None
            seen.add(nxt)
            ov = self.page(nxt)
            if ov is None:
                return rowid, None
            take = min(size - have, u - 4)
            parts.append(ov[4:4 + take])
            have += take
            nxt, = struct.unpack_from(">I", ov, 0)
        return rowid, b"".join(parts)

    def rows(self, root: int) -> Iterator[tuple[int, bytes | None]]:
        """``(rowid, payload)`` of a table b-tree in rowid order; ``payload`` is None for a
        row with a missing overflow page. Missing or malformed subtrees are skipped (and
        counted for :meth:`summary`)."""
        seen: set[int] = set()

        def walk(n: int) -> Iterator[tuple[int, bytes | None]]:
            if n in seen:
                self.bad.add(n)
                return
            seen.add(n)
            page = self.page(n)
            if page is None:
                return
            base = 100 if n == 1 else 0
            kind = page[base]
            try:
                ncells, = struct.unpack_from(">H", page, base + 3)
                if kind == 0x05:          # interior table page
                    right, = struct.unpack_from(">I", page, base + 8)
                    ptrs = struct.unpack_from(f">{ncells}H", page, base + 12)
                    children = [struct.unpack_from(">I", page, p)[0] for p in ptrs]
                elif kind == 0x0D:        # leaf table page
                    ptrs = struct.unpack_from(f">{ncells}H", page, base + 8)
                    cells = [self._payload(page, p) for p in ptrs]
                else:
                    self.bad.add(n)
                    return
            except (struct.error, IndexError):
                self.bad.add(n)
                return
            if kind == 0x05:
                for child in children:
                    yield from walk(child)
                yield from walk(right)
            else:
                yield from cells

        yield from walk(root)

    def table(self, root: int) -> Iterator[tuple[int, list[Any] | None]]:
        for rowid, payload in self.rows(root):
            if payload is None:
                self.incomplete_rows += 1
                yield rowid, None
                continue
            try:
                yield rowid, _record(payload)
            except (ValueError, IndexError, struct.error):
                self.incomplete_rows += 1
                yield rowid, None

    def summary(self, what: str) -> None:
        if self.header_pages > self.n_pages:
            self.report(f"{self.path}: truncated: {self.n_pages} of the {self.header_pages} "
                        f"pages its header lists are present")
        missing = sorted(p for p in self.missing if p <= self.header_pages or
                         self.header_pages == 0)
        if missing:
            self.report(f"{self.path}: {len(missing)} page(s) missing (from page "
                        f"{missing[0]}); the {what} they held are lost")
        if self.bad:
            self.report(f"{self.path}: {len(self.bad)} malformed page(s) skipped")
        if self.incomplete_rows:
            self.report(f"{self.path}: {self.incomplete_rows} {what} incomplete or "
                        "malformed; skipped")

    def close(self) -> None:
        self.f.close()


def _scan_sqlite(path: Path, report: Report) -> Iterator[tuple[str, str, int, bytes]]:
    """Every complete row of a rosbag2 ``.db3``'s ``messages`` table, in rowid (= recording)
    order, read from the pages that are present."""
    try:
        db = _SqliteFile(path, report)
    except BagError as exc:
        report(str(exc))
        return
    try:
        roots = {}
        for _rowid, rec in db.table(1):
            if rec and len(rec) >= 4 and rec[0] == "table" and isinstance(rec[3], int):
                roots[rec[1]] = rec[3]
        if "messages" not in roots or "topics" not in roots:
            report(f"{path}: the bag's tables (topics, messages) cannot be found")
            return
        topics: dict[int, tuple[str, str]] = {}
        for rowid, rec in db.table(roots["topics"]):
            if rec and len(rec) >= 3 and isinstance(rec[1], str) and isinstance(rec[2], str):
                topics[rowid] = (rec[1], rec[2])
        unknown = 0
        for _rowid, rec in db.table(roots["messages"]):
            if rec is None:
                continue
            if len(rec) < 4 or not isinstance(rec[3], bytes) or not isinstance(rec[2], int):
                db.incomplete_rows += 1
                continue
            t = topics.get(rec[1])
            if t is None:
                unknown += 1
                continue
            yield t[0], t[1], int(rec[2]), rec[3]
        if unknown:
            report(f"{path}: {unknown} messages of topics whose definition is lost; skipped")
        if (path.parent / (path.name + "-wal")).exists():
            report(f"{path}: its write-ahead log ({path.name}-wal) is not read")
        db.summary("messages")
    finally:
        db.close()
