"""rosbag2 bags (sqlite3 and MCAP) through the ``rosbags`` library: opening and describing a
bag, and a writer that is generic over message types.

Reading: :func:`open_bag_reader` opens a bag (one-line :class:`BagError` when it cannot),
:func:`bag_topics` lists its topics, :func:`is_bag_directory` recognises one. The frame
source over one ``sensor_msgs/msg/Image`` topic is
:class:`ttimpact_ros.io.sources.BagSource` (``kind='bag'``).

Damaged bags: rosbags refuses a bag whose recording was cut short (no ``metadata.yaml``, an
MCAP file without its footer, a truncated last chunk, a ``.db3`` shorter than its header says)
and stops at the first unreadable region. :class:`SalvagedBag` then reads the storage files
directly -- MCAP records and chunks, SQLite table b-tree pages, through
:mod:`ttimpact_ros.io.salvage` -- and yields every message that is complete, with one-line
reports (:attr:`SalvagedBag.damage`) of what it could not read. It only reads; the bag is
never modified.

Writing: :class:`BagWriter` writes any message type of its typestore (ROS 2 Jazzy by
default); extra ``.msg`` definitions (e.g. ``ttimpact_msgs/msg/TimeToImpact``) are
registered with ``get_types_from_msg``. :meth:`BagWriter.write_image` is the Image helper.
Stamps are kept in integer nanoseconds inside the bag; through float seconds they survive to
within 0.25 us at epoch times (float64 resolution).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping

import numpy as np
import yaml

from ttimpact_ros.io.image_codec import array_to_image_fields
from ttimpact_ros.io.salvage import scan_mcap, scan_sqlite
from ttimpact_ros.io.topics import DEFAULT_FRAME_ID

IMAGE_TYPE = "sensor_msgs/msg/Image"
STORAGES: tuple[str, ...] = ("sqlite3", "mcap")


class BagError(ValueError):
    """A bag cannot be read or written as asked (one-line message)."""


def one_line(exc: BaseException) -> str:
    """The first line of an exception's message (rosbags' can span many); an ``OSError``
    as Python words it, with its errno text and file name."""
    if isinstance(exc, OSError):
        text = str(exc)
    else:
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
                  frame_id: str = DEFAULT_FRAME_ID) -> Any:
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
                    frame_id: str = DEFAULT_FRAME_ID) -> None:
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
                    yield from scan_mcap(f, rep)
                else:
                    yield from scan_sqlite(f, rep)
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
