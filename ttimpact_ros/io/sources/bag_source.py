"""One image topic of a rosbag2 bag (``kind='bag'``: directory, ``.db3`` or ``.mcap``) as a
frame source; reading and writing bags is :mod:`ttimpact_ros.io.bag`.

The timestamp of a frame is its ``header.stamp`` (when the light hit the sensor), or the
bag's receive time when the stamp is zero. A colour, YUV 4:2:2 or Bayer topic yields its
luminance, converted exactly as the processor converts a live image
(:func:`~ttimpact_ros.io.image_codec.image_to_luminance`: mono8, or mono16 for the 16-bit
encodings; ``info.recorded_encoding`` names what was recorded). A message in another
encoding, or of another size than the first, is skipped and reported in ``skipped`` (the first
readable message decides: an unsupported encoding there raises
:class:`~ttimpact_ros.io.image_codec.UnsupportedEncoding` naming topic and encoding).

Damaged bags: a message that cannot be deserialised or decoded is skipped and
reported; a bag rosbags cannot open (a recording cut short, a truncated last chunk) is read
through :class:`~ttimpact_ros.io.bag.SalvagedBag`, whose damage reports become
``info.warnings``; when rosbags fails part-way through a bag, the rest is read through the
salvage reader from where rosbags stopped. Only a bag without one readable image on the topic
raises.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Iterator

import numpy as np

from ttimpact_ros.core.intensity import default_bit_depth
from ttimpact_ros.io.bag import (IMAGE_TYPE, BagError, SalvagedBag, bag_topics, one_line,
                                 open_bag_reader, seconds_of_stamp)
from ttimpact_ros.io.image_codec import (ENCODING_DTYPES, LUMINANCE_ENCODINGS,
                                         UnsupportedEncoding, image_to_luminance)
from ttimpact_ros.io.sources.frame_source import FrameSource, SourceInfo


class BagSource(FrameSource):
    """Frames of one image topic of a rosbag2 bag (directory, ``.db3`` or ``.mcap``).

    Parameters
    ----------
    path : str or Path
    topic : str, optional
        The image topic; required when the bag has several.
    bit_depth : int, optional
        Significant bits of mono16 data (default 12, the project's sensor; ROS images do
        not carry it).

    Notes
    -----
    ``frames`` is the topic's message count; ``fps`` and ``duration_s`` are estimated from
    the bag's time span (``(frames - 1) / span``) without reading the images.
    """

    def __init__(self, path: str | Path, *, topic: str | None = None,
                 bit_depth: int | None = None) -> None:
        super().__init__()
        self.path = str(path)
        self._reader = open_bag_reader(path)
        try:
            self._setup(topic, bit_depth)
        except BaseException:
            self._reader.close()
            raise

    def _setup(self, topic: str | None, bit_depth: int | None) -> None:
        reader = self._reader
        topics = bag_topics(reader)
        images = [t for t, d in topics.items() if d["type"] == IMAGE_TYPE]
        if topic is None:
            if not images:
                raise BagError(f"{self.path}: no {IMAGE_TYPE} topic (topics: "
                               f"{', '.join(topics) or 'none'})")
            if len(images) > 1:
                raise BagError(f"{self.path}: {len(images)} image topics "
                               f"({', '.join(images)}); choose one with --topic")
            topic = images[0]
        elif topic not in topics:
            raise BagError(f"{self.path}: no topic '{topic}' (topics: "
                           f"{', '.join(topics) or 'none'})")
        elif topics[topic]["type"] != IMAGE_TYPE:
            raise BagError(f"{self.path}: topic '{topic}' is {topics[topic]['type']}, not "
                           f"{IMAGE_TYPE}")
        self.topic = topic
        self._conns = [c for c in reader.connections if c.topic == topic]
        n = topics[topic]["count"]
        if n == 0:
            raise BagError(f"{self.path}: topic '{topic}' holds no messages")
        first = self._first_message()
        warnings: tuple[str, ...] = ()
        if isinstance(reader, SalvagedBag):
            warnings = (f"{self.path}: damaged bag, read directly from its storage files "
                        f"({n} messages in complete records on '{topic}')", *reader.damage)
        arr = image_to_luminance(first, topic=topic)        # UnsupportedEncoding if not
        dtype = arr.dtype
        native = first.encoding in ENCODING_DTYPES
        encoding = first.encoding if native else ("mono16" if dtype == np.uint16 else "mono8")
        if dtype.kind == "f":
            bits = 32
        elif bit_depth is not None:
            bits = int(bit_depth)
        else:
            bits = default_bit_depth(dtype)
        span_s = (reader.end_time - reader.start_time) / 1e9 if n > 1 else 0.0
        fps = (n - 1) / span_s if span_s > 0 else None
        self._shape = arr.shape
        self._encoding = first.encoding
        self._info = SourceInfo(
            kind="bag", path=self.path, width=int(arr.shape[1]), height=int(arr.shape[0]),
            encoding=encoding, bit_depth=bits, fps=fps, frames=int(n),
            duration_s=span_s, topic=topic, topics=topics, warnings=warnings,
            recorded_encoding=None if native else first.encoding)

    def _decode(self, reader: Any, conn: Any, t_ns: int, raw: bytes) -> Any:
        try:
            return reader.deserialize(raw, conn.msgtype)
        except Exception as exc:
            raise BagError(f"{self.path}: topic '{conn.topic}': cannot deserialise the "
                           f"message at {t_ns} ns: {one_line(exc)}; skipped") from None

    def _first_message(self) -> Any:
        """The first message that deserialises into an image (damaged ones before it are
        reported when iterating)."""
        errors = []
        for reader, conn, t_ns, raw in self._raw_messages(report=errors.append):
            try:
                msg = self._decode(reader, conn, t_ns, raw)
                image_to_luminance(msg, topic=self.topic)
                return msg
            except UnsupportedEncoding:
                return msg
            except ValueError as exc:  # BagError included
                errors.append(str(exc))
        raise BagError(f"{self.path}: topic '{self.topic}' holds no readable message"
                       + (f" ({errors[0]})" if errors else ""))

    def _raw_messages(self, report: Any) -> Iterator[tuple[Any, Any, int, bytes]]:
        """``(reader, connection, time ns, raw)`` of the topic's messages. When rosbags fails
        part-way (a damaged chunk or page), the rest comes from :class:`SalvagedBag`, from
        the first message after the last one delivered."""
        it = self._reader.messages(connections=self._conns)
        last_t: int | None = None
        at_last = 0          # messages delivered with time == last_t
        while True:
            try:
                conn, t_ns, raw = next(it)
            except StopIteration:
                return
            except Exception as exc:  # noqa: BLE001 - rosbags' readers raise assorted types
                if isinstance(self._reader, SalvagedBag):
                    report(f"{self.path}: reading failed ({one_line(exc)}); the rest is lost")
                    return
                report(f"{self.path}: rosbags stopped reading ({one_line(exc)}); the rest "
                       "is read directly from the storage files")
                break
            yield self._reader, conn, t_ns, raw
            at_last = at_last + 1 if t_ns == last_t else 1
            last_t = t_ns
        try:
            salvage = SalvagedBag(self.path, reason="read through after rosbags failed")
        except BagError as exc:
            report(f"{exc}; the rest is lost")
            return
        for line in salvage.damage[1:]:
            report(line)
        skip = at_last
        for conn, t_ns, raw in salvage.messages(connections=self._conns):
            if last_t is not None and t_ns < last_t:
                continue
            if t_ns == last_t and skip:
                skip -= 1
                continue
            yield salvage, conn, t_ns, raw

    def _iter(self) -> Iterator[tuple[float, np.ndarray]]:
        for reader, conn, t_ns, raw in self._raw_messages(report=self.skipped.append):
            try:
                msg = self._decode(reader, conn, t_ns, raw)
            except BagError as exc:
                self.skipped.append(str(exc))
                continue
            if msg.encoding != self._encoding:
                self.skipped.append(str(UnsupportedEncoding(msg.encoding, self.topic))
                                    if msg.encoding not in LUMINANCE_ENCODINGS else
                                    f"topic '{self.topic}': message at {t_ns} ns in "
                                    f"{msg.encoding}, stream is {self._encoding}; skipped")
                continue
            try:
                arr = image_to_luminance(msg, topic=self.topic)
            except ValueError as exc:
                self.skipped.append(f"topic '{self.topic}': message at {t_ns} ns: {exc}; "
                                    "skipped")
                continue
            if arr.shape != self._shape:
                self.skipped.append(f"topic '{self.topic}': {arr.shape[1]} x {arr.shape[0]} "
                                    f"image in a {self._shape[1]} x {self._shape[0]} stream; "
                                    f"skipped")
                continue
            st = msg.header.stamp
            t = seconds_of_stamp(st) if (st.sec or st.nanosec) else t_ns / 1e9
            yield t, arr

    def close(self) -> None:
        r, self._reader = getattr(self, "_reader", None), None
        if r is not None:
            r.close()
