"""The complete rows of a damaged rosbag2 ``.db3`` (SQLite), read page by page.

:func:`scan_sqlite` reads the file's table b-trees itself -- the schema table on page 1,
then the bag's ``topics`` and ``messages`` tables -- from the pages that are present: a
truncated file loses the rows on its missing pages (and those whose overflow chain runs into
them), a malformed page loses its subtree; every other complete row is read, in rowid
(= recording) order. The write-ahead log is not read.
"""
from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import Any, Callable, Iterator

_SQLITE_MAGIC = b"SQLite format 3\x00"
_INTERIOR_TABLE_PAGE, _LEAF_TABLE_PAGE = 0x05, 0x0D
#: Bytes of an integer column per record serial type.
_INT_SIZES = {1: 1, 2: 2, 3: 3, 4: 4, 5: 6, 6: 8}


def _varint(buf: bytes, off: int) -> tuple[int, int]:
    """SQLite varint at ``off``: (value, offset after it)."""
    v = 0
    for i in range(8):
        b = buf[off + i]
        v = (v << 7) | (b & 0x7F)
        if b < 0x80:
            return v, off + i + 1
    return (v << 8) | buf[off + 8], off + 9


def _columns(payload: bytes) -> list[Any]:
    """The column values of an SQLite record (integers, floats, text, blobs, None).

    Raises ``ValueError``, ``IndexError`` or ``struct.error`` on a malformed record."""
    hsize, off = _varint(payload, 0)
    types = []
    while off < hsize:
        t, off = _varint(payload, off)
        types.append(t)
    out: list[Any] = []
    pos = hsize
    for t in types:
        if t == 0:
            out.append(None)
        elif t in _INT_SIZES:
            n = _INT_SIZES[t]
            out.append(int.from_bytes(payload[pos:pos + n], "big", signed=True))
            pos += n
        elif t == 7:
            out.append(struct.unpack_from(">d", payload, pos)[0])
            pos += 8
        elif t in (8, 9):         # the constants 0 and 1
            out.append(t - 8)
        elif t >= 12:             # blob (even) or text (odd)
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
    (truncated) and malformed pages; what was lost is counted for :meth:`summary`.

    Raises ``ValueError`` when the file has no SQLite header."""

    def __init__(self, path: Path, report: Callable[[str], None]) -> None:
        self.path, self.report = path, report
        self.f = open(path, "rb")
        head = self.f.read(100)
        if len(head) < 100 or head[:16] != _SQLITE_MAGIC:
            self.f.close()
            raise ValueError(f"{path}: not an SQLite database (bad header)")
        ps, = struct.unpack_from(">H", head, 16)
        self.page_size = 65536 if ps == 1 else ps
        self.usable = self.page_size - head[20]       # less the reserved bytes per page
        self.n_pages = os.fstat(self.f.fileno()).st_size // self.page_size
        self.header_pages, = struct.unpack_from(">I", head, 28)
        self.missing: set[int] = set()
        self.bad: set[int] = set()
        self.incomplete_rows = 0

    def page(self, n: int) -> bytes | None:
        """Page ``n`` (1-based), None when the file ends before it."""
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
        # the part kept on the leaf page, as the file format defines it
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
        row with a missing overflow page. Missing or malformed subtrees are skipped."""
        seen: set[int] = set()

        def walk(n: int) -> Iterator[tuple[int, bytes | None]]:
            if n in seen:
                self.bad.add(n)
                return
            seen.add(n)
            page = self.page(n)
            if page is None:
                return
            base = 100 if n == 1 else 0           # page 1 starts with the file header
            kind = page[base]
            try:
                ncells, = struct.unpack_from(">H", page, base + 3)
                if kind == _INTERIOR_TABLE_PAGE:
                    right, = struct.unpack_from(">I", page, base + 8)
                    ptrs = struct.unpack_from(f">{ncells}H", page, base + 12)
                    children = [struct.unpack_from(">I", page, p)[0] for p in ptrs]
                elif kind == _LEAF_TABLE_PAGE:
                    ptrs = struct.unpack_from(f">{ncells}H", page, base + 8)
                    cells = [self._payload(page, p) for p in ptrs]
                else:
                    self.bad.add(n)
                    return
            except (struct.error, IndexError):
                self.bad.add(n)
                return
            if kind == _INTERIOR_TABLE_PAGE:
                for child in children:
                    yield from walk(child)
                yield from walk(right)
            else:
                yield from cells

        yield from walk(root)

    def table(self, root: int) -> Iterator[tuple[int, list[Any] | None]]:
        """``(rowid, columns)`` of a table b-tree; ``columns`` is None for a row that is
        incomplete or malformed (counted)."""
        for rowid, payload in self.rows(root):
            if payload is None:
                self.incomplete_rows += 1
                yield rowid, None
                continue
            try:
                yield rowid, _columns(payload)
            except (ValueError, IndexError, struct.error):
                self.incomplete_rows += 1
                yield rowid, None

    def summary(self, what: str) -> None:
        """Report what was lost reading the file (``what``: the rows, e.g. "messages")."""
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


def _table_roots(db: _SqliteFile) -> dict[str, int]:
    """``{table name: root page}`` from the schema table (page 1)."""
    roots = {}
    for _rowid, rec in db.table(1):
        if rec and len(rec) >= 4 and rec[0] == "table" and isinstance(rec[3], int):
            roots[rec[1]] = rec[3]
    return roots


def scan_sqlite(path: Path, report: Callable[[str], None]
                ) -> Iterator[tuple[str, str, int, bytes]]:
    """``(topic, message type, time ns, raw CDR)`` of every complete row of a rosbag2
    ``.db3``'s ``messages`` table, in rowid (= recording) order, read from the pages that
    are present. ``report`` gets one line per problem.

    Raises
    ------
    OSError
        The file cannot be opened or read.
    """
    try:
        db = _SqliteFile(path, report)
    except ValueError as exc:
        report(str(exc))
        return
    try:
        roots = _table_roots(db)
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
