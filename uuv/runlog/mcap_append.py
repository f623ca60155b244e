"""Messages appended to an open mcap `Writer`'s chunk as packed records, the chunk held in a numpy buffer
that compiled code writes into too, without mcap's per-message objects.

Why: mcap 1.6's `Writer.add_message` builds a `Message` dataclass, then writes its record field by
field through `RecordBuilder` (a struct.pack and a write per field, and a seek back to fill in the
length): about a dozen Python calls a message. The lockstep processes log 5-7 messages a step, so
that was the largest item of their idle-time log writing. Here a record's fixed part is one
`struct.pack`, and a message leaves only a mark (channel, log time, offset) in a numpy array; the
chunk's message indexes, its times and the file's statistics are made from the marks when the chunk
closes: the same bytes, indexes, statistics and chunk boundaries as `add_message`
(`tests/test_mcap_log.py` compares the files byte for byte), at a fraction of the calls.

Why numpy (`OpenChunk`): with the fast kernel the log renders a step's messages in compiled calls
(`compiled_log`) straight into the chunk's buffer and marks, no bytes object made on the way. The
buffer stands in for the chunk builder's BytesIO, so mcap's own records (a channel registered
mid-chunk) go into it in their place and its size is what mcap's Writer sees.

Closing a chunk is split too (`_SplitChunk`): closing a 256-KB chunk at once (lz4 0.56 ms, its CRC
0.1 ms, quiet) was the longest unit of a process's idle-time log writing, and a datagram that
arrived meanwhile waited for it. Once a chunk holds more than one lz4 block (64 KB) its bytes are
fed to an lz4 frame compressor and to its CRC as they are appended, a block compressed whenever
one fills (~0.14 ms, in the append that fills it), so the close compresses only the last block.
lz4's frame is the same as `lz4.frame.compress` of the whole chunk when it is fed in pieces smaller
than a block and the chunk is larger than one (its header, which holds the size, is made at the
close); a chunk of one block is compressed at its close, as mcap does. The CRC is zlib's CRC-32 by
fastcrc (`iso_hdlc`, chained as `zlib.crc32` chains): 2.6 against 9.1 us a 16-KB piece, side by side.

It reaches into the Writer's private state (mcap 1.6: its statistics, chunk builder, chunk size and
the records and indexes a close writes); on a Writer without them (another mcap version, no
chunking, another compression) `appender` returns the Writer's own `add_message`, leaves its close
alone and gives no OpenChunk, so a version change costs speed, never correctness.
"""

import struct
from collections.abc import Callable

import lz4.frame
import numpy as np
from fastcrc.crc32 import iso_hdlc as crc32
from mcap.opcode import Opcode
from mcap.records import Chunk, ChunkIndex
from mcap.writer import CompressionType, IndexType, Writer

# opcode, record length, then the Message record's fixed fields: channel id, sequence, log time, publish time
MESSAGE_HEAD = struct.Struct("<BQHIQQ")
FIXED = MESSAGE_HEAD.size - 9  # the record length counts what follows the opcode and the length
_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, record length, channel id, the records' length
FILL, MARKS = 0, 1  # OpenChunk.meta: the buffer's bytes, the messages marked
LZ4_BLOCK = 64 * 1024  # lz4.frame's default block size (mcap compresses with its defaults)
PIECE = 16 * 1024  # bytes fed to the compressor at a time: below a block, so every block is compressed whole

Append = Callable[[int, int, bytes, int], None]  # (channel id, log time, data, publish time)
AppendMany = Callable[[list, int], None]  # ([(channel id, log time, data), ...], publish time)


class OpenChunk:
    """The open chunk's records: `data[:meta[FILL]]`, and a mark (channel id, log time, offset) per
    message in `marks[:3 * meta[MARKS]]`. Compiled writers append to them and return False when full
    (`grow` then makes room); BytesIO's interface (`write`, `seek`, `tell`, ...) is mcap's, for the
    records its Writer puts in the chunk itself."""

    def __init__(self, chunk_size: int):
        self.data = np.empty(2 * chunk_size + 4 * LZ4_BLOCK, dtype=np.uint8)
        self.marks = np.empty(3 * 4096, dtype=np.int64)
        self.meta = np.zeros(2, dtype=np.int64)
        self.view = memoryview(self.data)
        self._at = None  # mcap's write position while it patches a record's length (`seek`)
        self.written: Callable[[int], None] = lambda size: None  # `appender`'s: after a message, at that size

    def grow(self, size: int, marks: int = 1) -> None:
        """Room for `size` more bytes and `marks` more messages."""
        fill, count = int(self.meta[FILL]), int(self.meta[MARKS])
        if fill + size > self.data.size:
            data = np.empty(2 * (fill + size), dtype=np.uint8)
            data[:fill] = self.data[:fill]
            self.data, self.view = data, memoryview(data)
        if 3 * (count + marks) > self.marks.size:
            self.marks = np.concatenate([self.marks[:3 * count], np.empty(3 * (count + marks) * 2, np.int64)])

    def append(self, channel_id: int, log_time: int, data, publish_time: int) -> int:
        """One message's record and mark; the buffer's new size."""
        fill, count = int(self.meta[FILL]), int(self.meta[MARKS])
        end = fill + MESSAGE_HEAD.size + len(data)
        if end > self.data.size or 3 * count + 3 > self.marks.size:
            self.grow(end - fill)
        self.view[fill:fill + MESSAGE_HEAD.size] = MESSAGE_HEAD.pack(Opcode.MESSAGE, FIXED + len(data), channel_id, 0,
                                                                     log_time, publish_time)
        self.view[fill + MESSAGE_HEAD.size:end] = data
        self.marks[3 * count:3 * count + 3] = channel_id, log_time, fill
        self.meta[FILL], self.meta[MARKS] = end, count + 1
        return end

    def reset(self) -> None:
        self.meta[:] = 0

    # -- BytesIO's interface, for mcap's own records (RecordBuilder) ---------------------------------------
    def write(self, data) -> int:
        at = self.tell()
        end = at + len(data)
        if end > self.data.size:
            self.grow(end - int(self.meta[FILL]), 0)
        self.view[at:end] = data
        if self._at is None:
            self.meta[FILL] = end
        else:
            self._at = end
        return len(data)

    def tell(self) -> int:
        return int(self.meta[FILL]) if self._at is None else self._at

    def seek(self, at: int) -> None:
        self._at = None if at == int(self.meta[FILL]) else at

    def getvalue(self) -> bytes:
        return bytes(self.view[:int(self.meta[FILL])])

    def close(self) -> None:
        """RecordBuilder.end's, after `getvalue`: the records are kept until the chunk closes (`_SplitChunk`)."""


def appender(writer: Writer) -> tuple[Append, AppendMany, OpenChunk | None]:
    """`writer.add_message(channel_id, log_time, data, publish_time)` with sequence 0, as one packed
    record; the same for a list of messages with one publish time (the idle log's batches: a lockstep
    step's 4-8 messages); and the OpenChunk they append to, for compiled writers (None: mcap's own
    path, whose `add_message` both calls are then)."""
    try:
        chunk = writer._Writer__chunk_builder
        chunk_size = writer._Writer__chunk_size
        chunk.record_writer._buffer  # noqa: B018 -- the buffer replaced (checked here: private too)
        split = _SplitChunk(writer)
    except AttributeError:  # another mcap, or a Writer without chunks (its chunk builder None)
        split = None
    if split is None or not split.installed:
        def add_many(records: list, publish_time: int) -> None:
            for channel_id, log_time, data in records:
                writer.add_message(channel_id, log_time, data, publish_time)
        return writer.add_message, add_many, None
    open_chunk = split.open_chunk
    put = open_chunk.append

    def append(channel_id: int, log_time: int, data: bytes, publish_time: int) -> None:
        written(put(channel_id, log_time, data, publish_time))

    def append_many(records: list, publish_time: int) -> None:
        for channel_id, log_time, data in records:
            written(put(channel_id, log_time, data, publish_time))

    def written(size: int) -> None:
        """After a message of the open chunk: the chunk closed past its size, or the next piece fed."""
        if size > chunk_size:
            split.close()
        elif size > LZ4_BLOCK and size - split.fed >= PIECE:
            split.feed()  # a piece at a time: a call per message made a message 2.6 -> 4.7 us (side by side)

    open_chunk.written = written
    return append, append_many, open_chunk


class _SplitChunk:
    """The open chunk (an OpenChunk in place of the chunk builder's BytesIO), its lz4 frame and CRC
    computed as it grows; installed as the Writer's chunk close (mcap 1.6's `__finalize_chunk`, whose
    records, indexes and statistics it writes the same) where the Writer compresses with lz4 and keeps
    the private state it needs, else `installed` is False and the Writer's close stays."""

    def __init__(self, writer: Writer):
        self.writer = writer
        self.chunk = writer._Writer__chunk_builder
        self.statistics = writer._Writer__statistics
        self.records = writer._Writer__record_builder
        self.stream = writer._Writer__stream
        self.write_out = writer._Writer__flush
        self.index_types, self.crcs = writer._Writer__index_types, writer._Writer__enable_crcs
        self.installed = self.chunk is not None and writer._Writer__compression == CompressionType.LZ4
        if self.installed:
            self.open_chunk = OpenChunk(writer._Writer__chunk_size)
            pending = self.chunk.record_writer._buffer.getvalue()  # what mcap put in the chunk already
            self.chunk.record_writer._buffer = self.open_chunk
            self.open_chunk.write(pending)
            writer._Writer__finalize_chunk = self.close
        self._reset()

    def _reset(self) -> None:
        self.fed, self.crc, self.compressor, self.parts = 0, 0, None, []

    def feed(self) -> None:
        """Compress and checksum what the chunk gained since the last call (only past one block)."""
        end = int(self.open_chunk.meta[FILL])
        if self.compressor is None:
            self.compressor = lz4.frame.LZ4FrameCompressor()
            self.compressor.begin()  # without the size: the close writes the header (`_frame`)
        view = self.open_chunk.view
        for at in range(self.fed, end, PIECE):
            piece = view[at:min(at + PIECE, end)]
            self.crc = crc32(piece, self.crc)
            if out := self.compressor.compress(piece):
                self.parts.append(out)
        self.fed = end

    def _frame(self, data_size: int) -> bytes:
        """The whole lz4 frame of the chunk fed so far (`feed`), as `lz4.frame.compress` makes it."""
        self.parts.append(self.compressor.flush())
        return lz4.frame.LZ4FrameCompressor().begin(data_size) + b"".join(self.parts)

    def _marked(self, marks: np.ndarray) -> tuple[list[tuple[int, int, int]], bytes]:
        """The file's statistics for the chunk's messages, as `add_message` keeps them one by one, and
        the message indexes' content: (channel id, start, end) for each of the chunk's channels in the
        order they were first seen (the order of mcap's counts and indexes), and the bytes of every
        message's (log time, offset), channel by channel, in the chunk's order within each (the channel's
        are [16 * start:16 * end]). One stable sort by channel instead of `np.unique` and a mask and a
        copy a channel: 111-180 -> 54-56 us a 700-message chunk of 8 channels (a throwaway loop, the two
        side by side, 4 rounds)."""
        statistics, times = self.statistics, marks[:, 1]
        first, last = int(times.min()), int(times.max())
        if statistics.message_count:
            first = min(first, statistics.message_start_time)
        statistics.message_start_time = first
        statistics.message_end_time = max(last, statistics.message_end_time)
        statistics.message_count += len(marks)
        order = np.argsort(marks[:, 0], kind="stable")
        grouped = marks[order]
        ids = grouped[:, 0]
        starts = np.flatnonzero(ids[1:] != ids[:-1]) + 1
        bounds = np.concatenate(([0], starts, [len(ids)])).tolist()
        channels = []
        for i in np.argsort(order[bounds[:-1]]).tolist():  # by each channel's first message
            start, end = bounds[i], bounds[i + 1]
            channel_id = int(ids[start])
            statistics.channel_message_counts[channel_id] += end - start
            channels.append((channel_id, start, end))
        return channels, grouped[:, 1:].astype("<u8").tobytes()

    def close(self) -> None:
        """mcap's chunk close (its records, indexes and statistics), with the chunk's frame and CRC
        mostly computed already."""
        open_chunk, records = self.open_chunk, self.records
        count = int(open_chunk.meta[MARKS])
        if count == 0:
            return
        marks = open_chunk.marks[:3 * count].reshape(count, 3)
        channels, pairs = self._marked(marks)
        self.statistics.chunk_count += 1
        size = int(open_chunk.meta[FILL])
        if size > LZ4_BLOCK:
            self.feed()
            compressed, crc = self._frame(size), self.crc
        else:  # one block: lz4's one-shot frame of it is not the streamed one
            data = open_chunk.view[:size]
            compressed, crc = lz4.frame.compress(data), crc32(data, 0)
        self._reset()
        record = Chunk(compression="lz4", data=compressed, message_start_time=int(marks[:, 1].min()),
                       message_end_time=max(int(marks[:, 1].max()), 0), uncompressed_crc=crc if self.crcs else 0,
                       uncompressed_size=size)
        self.write_out()
        start = self.stream.tell()
        record.write(records)
        index = ChunkIndex(message_start_time=record.message_start_time, message_end_time=record.message_end_time,
                           chunk_start_offset=start, chunk_length=records.count, message_index_offsets={},
                           message_index_length=0, compression=record.compression, compressed_size=len(compressed),
                           uncompressed_size=size)
        self.write_out()
        indexes_start = self.stream.tell()
        if self.index_types & IndexType.MESSAGE:
            for channel_id, start, end in channels:
                index.message_index_offsets[channel_id] = indexes_start + records.count
                records.write(_INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + 16 * (end - start), channel_id,
                                               16 * (end - start)))
                records.write(pairs[16 * start:16 * end])
        index.message_index_length = records.count
        self.write_out()
        self.writer._Writer__chunk_indices.append(index)
        open_chunk.reset()
        self.chunk.reset()  # its record writer's buffer: a new BytesIO, which the open chunk replaces again
        self.chunk.record_writer._buffer = open_chunk
