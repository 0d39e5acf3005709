"""The records of an MCAP file as a stream that survives damage: `_Records`.

Why not mcap's readers: they stop at the first damage, or pass it on unnoticed. On a log of 84
messages in 20 chunks (`python tools/bench_mcap.py --only damage --frames 20`): cut at 55%,
SeekingReader (what make_reader picks for a file) gives no message (it needs the summary at the
end: RecordLengthLimitExceeded), NonSeekingReader none in log-time order (EndOfFile) and the 44
before the cut in file order, then EndOfFile without saying where; with one byte of a chunk
flipped, their CRC checks stop the stream at that chunk (CRCValidationError: 44 or 0 messages),
and without them all 84 come out, one of them silently corrupt. `_Records` skips a chunk that fails
its CRC or does not decompress, names the topics its message indexes list, and reads on (76 of the
80 sweeps, one bad_chunk problem); a cut file gives every message before the cut (the same 40
sweeps) and says at which byte and in which record it ends.
"""

from __future__ import annotations

import heapq
import io
import os
import struct
import zlib
from collections.abc import Callable, Iterator

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, Metadata, Schema

from sportcap.formats.lidar_mcap.pointcloud import _Undecodable
from sportcap.formats.lidar_mcap.schema import _MAGIC, _MAX_CHUNK

_MAX_REORDER_BYTES = 1 << 30  # decompressed chunks held at once to put out-of-order messages in order

class _Fatal(Exception):
    """The file cannot be read past this point."""


class _NotMcap(_Fatal):
    pass


_OPCODE_NAMES = {int(o): o.name.title().replace("_", "") for o in Opcode}  # Chunk, MessageIndex, ...


class _Records:
    """Streams an MCAP file's schemas, channels, messages and metadata without its summary,
    one chunk in memory at a time, checking chunk and data-section CRCs.

    events() yields ("schema", Schema), ("channel", Channel), ("metadata", Metadata) and
    ("message", channel_id, log_time, data memoryview); it raises _Fatal where the file stops
    being readable. A chunk that fails its CRC or does not decompress is skipped and reported
    through `problem` with the topics its message indexes name.
    """

    def __init__(self, f, problem: Callable[..., None]):
        self._f = f
        self._problem = problem
        self.messages = 0
        self.topics: dict[int, str] = {}
        self._bad_chunk: tuple[str, dict[int, int]] | None = None
        self._zstd = zstandard.ZstdDecompressor()
        self._bad_chunk_seen = False
        st = os.fstat(f.fileno())
        self._size = st.st_size if st.st_size > 0 else None

    def events(self) -> Iterator[tuple]:
        f = self._f
        magic = f.read(8)
        if magic != _MAGIC:
            raise _NotMcap(f"not an MCAP file ({'empty' if not magic else f'starts with {magic!r}'})")
        crc, pos = zlib.crc32(magic), 8
        in_summary = False  # after DataEnd: repeated schemas/channels and indexes, not needed
        while True:
            head = f.read(9)
            if len(head) < 9:
                raise _Fatal(f"file ends at byte {pos + len(head)} without a footer")
            opcode, length = struct.unpack("<BQ", head)
            if opcode == 0:
                raise _Fatal(f"corrupt record at byte {pos} (opcode 0)")
            left = (self._size - pos - 9) if self._size is not None else _MAX_CHUNK
            if length > left:
                what = _OPCODE_NAMES.get(opcode, f"opcode {opcode:#x}")
                raise _Fatal(f"file ends inside a {what} record at byte {pos}: it needs {length} bytes, "
                             f"{max(left, 0)} are left")
            body = f.read(length)
            if len(body) < length:
                raise _Fatal(f"file ends inside the record at byte {pos}")
            if opcode != Opcode.MESSAGE_INDEX:
                self._report_bad_chunk()
            if opcode == Opcode.DATA_END:
                in_summary = True
                (expected,) = struct.unpack_from("<I", body.ljust(4, b"\0"))
                if expected and expected != crc and not self._bad_chunk_seen:
                    self._problem("data_crc", f"data section CRC mismatch (expected {expected:#010x}, "
                                  f"got {crc:#010x}): the file is corrupt")
            elif opcode == Opcode.FOOTER:
                if f.read(8) != _MAGIC:
                    raise _Fatal("no closing magic after the footer")
                return
            elif not in_summary:
                yield from self._record(opcode, pos, body)
            crc = zlib.crc32(body, zlib.crc32(head, crc))
            pos += 9 + length

    def _record(self, opcode: int, pos: int, body: bytes) -> Iterator[tuple]:
        if opcode == Opcode.CHUNK:
            try:
                inner = self._decompress(body)
            except _Undecodable as e:
                self._bad_chunk = (f"chunk at byte {pos} {e}", {})
                self._bad_chunk_seen = True
                return
            yield from _in_time_order(self._chunk_records(pos, inner))
        elif opcode == Opcode.MESSAGE_INDEX:
            if self._bad_chunk is not None and len(body) >= 6:  # name what the bad chunk held
                channel, n = struct.unpack_from("<HI", body)
                self._bad_chunk[1][channel] = n // 16
        else:
            yield from self._plain(opcode, body)

    _KINDS = {Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.METADATA: Metadata}

    def _plain(self, opcode: int, body) -> Iterator[tuple]:
        try:
            if opcode == Opcode.MESSAGE:
                channel, _seq, log_time, _pub = struct.unpack_from("<HIQQ", body)
                event = ("message", channel, log_time, memoryview(body)[22:])
                self.messages += 1
            elif opcode in self._KINDS:
                rec = self._KINDS[opcode].read(ReadDataStream(io.BytesIO(body)))
                event = (self._KINDS[opcode].__name__.lower(), rec)
                if opcode == Opcode.CHANNEL:
                    self.topics[rec.id] = rec.topic
            else:
                return  # indexes, attachments, unknown opcodes: nothing a stream of frames needs
        except (struct.error, ValueError, EndOfFile) as e:  # a short or garbled record
            self._problem("malformed_record", f"malformed {_OPCODE_NAMES[opcode]} record skipped ({type(e).__name__})")
            return
        yield event

    def _decompress(self, body: bytes):
        try:
            _t0, _t1, size, crc, n = struct.unpack_from("<QQQII", body)
            compression = body[32 : 32 + n].decode()
            (length,) = struct.unpack_from("<Q", body, 32 + n)
        except (struct.error, UnicodeDecodeError):
            raise _Undecodable("has a corrupt header") from None
        data = memoryview(body)[40 + n : 40 + n + length]
        if size > _MAX_CHUNK:
            raise _Undecodable(f"claims {size} uncompressed bytes")
        try:
            if compression == "zstd":
                out = self._zstd.decompress(data, max_output_size=size)
            elif compression == "lz4":
                out = lz4.frame.decompress(data)
            elif compression == "":
                out = data
            else:
                raise _Undecodable(f"uses unknown compression {compression!r}")
        except _Undecodable:
            raise
        except Exception as e:  # zstandard and lz4 raise assorted types on corrupt input
            raise _Undecodable(f"does not decompress ({type(e).__name__}: {e})") from None
        if len(out) != size:
            raise _Undecodable(f"decompresses to {len(out)} bytes, not {size}")
        if crc and zlib.crc32(out) != crc:
            raise _Undecodable("failed its CRC check")
        return out

    def _chunk_records(self, chunk_pos: int, data) -> Iterator[tuple]:
        pos = 0
        while pos < len(data):
            try:
                opcode, length = struct.unpack_from("<BQ", data, pos)
            except struct.error:
                length = len(data)
            if pos + 9 + length > len(data):  # a writer bug, or damage in a chunk without a CRC
                self._problem("chunk_overrun", f"chunk at byte {chunk_pos}: its records overrun it at offset {pos}; "
                              "rest of the chunk skipped")
                return
            yield from self._plain(opcode, memoryview(data)[pos + 9 : pos + 9 + length])
            pos += 9 + length

    def _report_bad_chunk(self):
        if self._bad_chunk is None:
            return
        what, counts = self._bad_chunk
        self._bad_chunk = None
        lost = ", ".join(f"{n} on {self.topics.get(c, f'channel {c}')}" for c, n in sorted(counts.items()))
        self._problem("bad_chunk", f"{what}: skipped its messages ({lost or 'topics unknown'})")

    def close(self):
        self._report_bad_chunk()

    def events_by_time(self, summary, chunks: list[ChunkIndex]) -> Iterator[tuple]:
        """events() for a file whose chunks overlap in time, its messages in log-time order: the
        summary's schemas and channels, then the chunks read where its chunk index puts them, in
        the order of their first message, merged (as the stock reader does; this one skips a
        damaged chunk and goes on). Chunks whose times overlap are held at once, up to
        _MAX_REORDER_BYTES; past that, messages go out as they are (reported once). The data
        section's CRC is not checked here: it covers the file in its stored order."""
        self.topics.update({c.id: c.topic for c in summary.channels.values()})
        for schema in summary.schemas.values():
            yield ("schema", schema)
        for channel in summary.channels.values():
            yield ("channel", channel)
        heap: list[tuple] = []
        left: dict[int, list[int]] = {}  # chunk number -> [messages not yet out, bytes]
        held = i = 0
        warned = False
        while i < len(chunks) or heap:
            if i < len(chunks) and (not heap or chunks[i].message_start_time <= heap[0][0]):
                if not heap or held <= _MAX_REORDER_BYTES:
                    size, records = self._read_chunk(chunks[i])
                    messages = [ev for ev in records if ev[0] == "message"]
                    yield from (ev for ev in records if ev[0] != "message")
                    for k, ev in enumerate(messages):
                        heapq.heappush(heap, (ev[2], i, k, ev[1], ev[3]))
                    if messages:
                        left[i] = [len(messages), size]
                        held += size
                    i += 1
                    continue
                if not warned:
                    warned = True
                    self._problem("out_of_order", f"messages out of time order across more than "
                                  f"{_MAX_REORDER_BYTES >> 20} MiB of chunks; the rest read partly in file order")
            log_time, c, _, channel, data = heapq.heappop(heap)
            yield ("message", channel, log_time, data)
            left[c][0] -= 1
            if not left[c][0]:
                held -= left.pop(c)[1]

    def _read_chunk(self, index: ChunkIndex) -> tuple[int, list[tuple]]:
        """(decompressed size, records) of the chunk an index entry points at; a damaged one is
        reported with the topics the index names for it, and gives no records."""
        pos = index.chunk_start_offset
        lost = ", ".join(self.topics.get(c, f"channel {c}") for c in sorted(index.message_index_offsets))
        lost = lost or "topics unknown"
        self._f.seek(pos)
        head = self._f.read(9)
        opcode, length = struct.unpack("<BQ", head) if len(head) == 9 else (None, 0)
        # the index's chunk_length counts the record's opcode and length
        if opcode != Opcode.CHUNK or 9 + length != index.chunk_length:
            self._problem("bad_chunk", f"no chunk at byte {pos}, where the summary's index puts one: "
                          f"skipped its messages ({lost})")
            return 0, []
        try:
            inner = self._decompress(self._f.read(length))
        except _Undecodable as e:
            self._problem("bad_chunk", f"chunk at byte {pos} {e}: skipped its messages ({lost})")
            return 0, []
        return len(inner), list(_in_time_order(self._chunk_records(pos, inner)))


def _in_time_order(records: Iterator[tuple]) -> Iterator[tuple]:
    """A chunk's records with its messages in log-time order (file order among equal times) after
    its schemas and channels, so each message's channel is known when it comes."""
    messages = []
    for ev in records:
        if ev[0] == "message":
            messages.append(ev)
        else:
            yield ev
    messages.sort(key=lambda ev: ev[2])
    yield from messages


def _overlapping_chunks(f) -> tuple | None:
    """(summary, chunk indexes by first message time) when the file's summary indexes chunks
    whose times overlap, i.e. messages were stored out of time order; None to stream the file as
    it is (ordered chunks, no summary, or a summary that cannot be read)."""
    from mcap.exceptions import McapError
    from mcap.reader import SeekingReader

    try:
        summary = SeekingReader(f, validate_crcs=False).get_summary()
    except (McapError, OSError, ValueError, EOFError, struct.error, KeyError, UnicodeDecodeError):
        summary = None
    finally:
        f.seek(0)
    if summary is None or not summary.chunk_indexes:
        return None
    end = None
    for c in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        if end is not None and c.message_start_time < end:
            order = sorted(summary.chunk_indexes, key=lambda c: (c.message_start_time, c.chunk_start_offset))
            return summary, order
        end = c.message_end_time if end is None else max(end, c.message_end_time)
    return None
