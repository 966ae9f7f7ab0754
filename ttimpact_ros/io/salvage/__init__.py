"""Salvage: the readable messages of a damaged rosbag2 bag, read straight from its storage
files when rosbags refuses the bag or stops part-way (a recording cut short, a truncated
last chunk or page, a chunk whose checksum fails). Only reads; the bag is never modified.

Modules: :mod:`.mcap_salvage` (:func:`scan_mcap`: MCAP records and chunks) and
:mod:`.sqlite_salvage` (:func:`scan_sqlite`: the SQLite table b-trees of a ``.db3``). Both
yield ``(topic, message type, time ns, raw CDR)`` in storage order and report each problem
as one line through a callback; :class:`ttimpact_ros.io.bag.SalvagedBag` puts them behind
the reader interface the bag frame source uses.

Why a hand-written MCAP parser and not the ``mcap`` package (1.6.0, measured on the damaged
bags of test/test_nodes_faults.py, 200 messages of 36 x 180 mono16, 81 per chunk): its
``StreamReader`` decodes a chunk only whole (``breakup_chunk`` lists every record before
yielding one, and the record framing raises ``EndOfFile`` before a truncated chunk is
delivered), so a bag cut inside its last chunk gives 162 messages where this parser gives
180 (the test requires 180), the zstd-compressed bag cut half-way into its last chunk 162
against 177; on a chunk whose checksum fails it either reads on without noticing
(``validate_crcs=False``, 200 messages and no report) or raises and loses the chunk and the
rest (``validate_crcs=True``, 81), where this parser reads all 200 and reports the mismatch;
its seeking ``make_reader`` needs the summary a cut-short recording lacks (0 messages).
Both read the same on the intact-framing cases (a file cut after its last chunk: 200; a
message that does not deserialise: 200; a file cut at byte 50: 0). Recovering the lost
messages would mean re-implementing the partial chunk read around it.
"""
from ttimpact_ros.io.salvage.mcap_salvage import scan_mcap
from ttimpact_ros.io.salvage.sqlite_salvage import scan_sqlite

__all__ = ["scan_mcap", "scan_sqlite"]
