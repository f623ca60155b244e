"""A message appended to an open mcap `Writer`'s chunk as one packed record, without mcap's per-message objects.

Why: mcap 1.6's `Writer.add_message` builds a `Message` dataclass, then writes its record field by
field through `RecordBuilder` (a struct.pack and a write per field, and a seek back to fill in the
length): about a dozen Python calls a message. The lockstep processes log 5-7 messages a step, so
that was the largest item of their idle-time log writing. Here the record's fixed part is one
`struct.pack` and the chunk's bookkeeping is done in place: the same bytes, the same message index,
statistics and chunk boundaries as `add_message` (`tests/test_mcap_log.py` compares the files byte
for byte), at a fraction of the calls.

Closing a chunk is split too (`_SplitChunk`): closing a 256-KB chunk at once (lz4 0.56 ms, its CRC
0.1 ms, quiet) was the longest unit of a process's idle-time log writing, and a datagram that
arrived meanwhile waited for it. Once a chunk holds more than one lz4 block (64 KB) its bytes are
fed to an lz4 frame compressor and to its CRC as they are appended, a block compressed whenever
one fills (~0.14 ms, in the append that fills it), so the close compresses only the last block.
lz4's frame is the same as `lz4.frame.compress` of the whole chunk when it is fed in pieces smaller
than a block and the chunk is larger than one (its header, which holds the size, is made at the
close); a chunk of one block is compressed at its close, as mcap does.

It reaches into the Writer's private state (mcap 1.6: its statistics, chunk builder, chunk size and
the records and indexes a close writes); on a Writer without them (another mcap version, no
chunking, another compression) `appender` returns the Writer's own `add_message` and leaves its
close alone, so a version change costs speed, never correctness.
"""

import struct
import zlib
from collections.abc import Callable
from io import BytesIO
from itertools import chain

import lz4.frame
from mcap.opcode import Opcode
from mcap.records import Chunk, ChunkIndex, MessageIndex
from mcap.writer import CompressionType, IndexType, Writer

# opcode, record length, then the Message record's fixed fields: channel id, sequence, log time, publish time
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_FIXED = _MESSAGE_HEAD.size - 9  # the record length counts what follows the opcode and the length
_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, record length, channel id, the records' length


class _PackedMessageIndex(MessageIndex):
    """A chunk's message index of one channel written as two packs, where `MessageIndex.write` makes
    two calls per message: closing a chunk of 1000 messages (256 KB) took 0.84-1.12 ms of a waiting
    loop, 0.53-0.81 ms with these (side by side, loaded; lz4 and the CRC are most of the rest)."""

    def write(self, stream) -> None:
        records = self.records
        stream.write(_INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + 16 * len(records), self.channel_id, 16 * len(records)))
        stream.write(struct.pack(f"<{2 * len(records)}Q", *chain.from_iterable(records)))


Append = Callable[[int, int, bytes, int], None]  # (channel id, log time, data, publish time)
AppendMany = Callable[[list, int], None]  # ([(channel id, log time, data), ...], publish time)


def appender(writer: Writer) -> tuple[Append, AppendMany]:
    """`writer.add_message(channel_id, log_time, data, publish_time)` with sequence 0, as one packed
    record; and the same for a list of messages with one publish time, in one call (the idle log's
    batches: a lockstep step's 4-8 messages; the same bytes as one `add_message` each)."""
    try:
        statistics = writer._Writer__statistics
        chunk = writer._Writer__chunk_builder
        chunk_size = writer._Writer__chunk_size
        finish_chunk = writer._Writer__finalize_chunk
        counts, indices = statistics.channel_message_counts, chunk.message_indices
        chunk.record_writer._buffer  # noqa: B018 -- the buffer appended to (checked here: private too)
        split = _SplitChunk(writer)
    except AttributeError:  # another mcap, or a Writer without chunks (its chunk builder None)
        def add_many(records: list, publish_time: int) -> None:
            for channel_id, log_time, data in records:
                writer.add_message(channel_id, log_time, data, publish_time)
        return writer.add_message, add_many
    if split.installed:
        finish_chunk, feed = split.close, split.feed
    else:
        feed = None
    pack = _MESSAGE_HEAD.pack

    def append(channel_id: int, log_time: int, data: bytes, publish_time: int) -> None:
        if statistics.message_count == 0 or log_time < statistics.message_start_time:
            statistics.message_start_time = log_time
        if log_time > statistics.message_end_time:
            statistics.message_end_time = log_time
        counts[channel_id] += 1
        statistics.message_count += 1
        if chunk.num_messages == 0 or log_time < chunk.message_start_time:
            chunk.message_start_time = log_time
        if log_time > chunk.message_end_time:
            chunk.message_end_time = log_time
        buffer = chunk.record_writer._buffer  # a new one after every chunk
        index = indices.get(channel_id)
        if index is None:
            index = indices[channel_id] = _PackedMessageIndex(channel_id=channel_id, records=[])
        index.records.append((log_time, buffer.tell()))
        chunk.num_messages += 1
        buffer.write(pack(Opcode.MESSAGE, _FIXED + len(data), channel_id, 0, log_time, publish_time))
        buffer.write(data)
        if buffer.tell() > chunk_size:
            finish_chunk()
        elif feed is not None and buffer.tell() > LZ4_BLOCK and buffer.tell() - split.fed >= PIECE:
            feed(buffer)  # a piece at a time: a call per message made a message 2.6 -> 4.7 us (side by side)

    def append_many(records: list, publish_time: int) -> None:
        """`append` of each record, its loop inlined: the file's and the chunk's bookkeeping kept in
        locals, stored back before a chunk closes and at the end."""
        count, start, end = statistics.message_count, statistics.message_start_time, statistics.message_end_time
        buffer, n = chunk.record_writer._buffer, chunk.num_messages
        chunk_start, chunk_end, at = chunk.message_start_time, chunk.message_end_time, buffer.tell()
        for channel_id, log_time, data in records:
            if count == 0 or log_time < start:
                start = log_time
            if log_time > end:
                end = log_time
            counts[channel_id] += 1
            count += 1
            if n == 0 or log_time < chunk_start:
                chunk_start = log_time
            if log_time > chunk_end:
                chunk_end = log_time
            index = indices.get(channel_id)
            if index is None:
                index = indices[channel_id] = _PackedMessageIndex(channel_id=channel_id, records=[])
            index.records.append((log_time, at))
            n += 1
            buffer.write(pack(Opcode.MESSAGE, _FIXED + len(data), channel_id, 0, log_time, publish_time))
            buffer.write(data)
            at += _MESSAGE_HEAD.size + len(data)
            if at > chunk_size:
                statistics.message_count, statistics.message_start_time, statistics.message_end_time = count, start, end
                chunk.num_messages, chunk.message_start_time, chunk.message_end_time = n, chunk_start, chunk_end
                finish_chunk()
                buffer, n = chunk.record_writer._buffer, chunk.num_messages
                chunk_start, chunk_end, at = chunk.message_start_time, chunk.message_end_time, buffer.tell()
            elif feed is not None and at > LZ4_BLOCK and at - split.fed >= PIECE:
                feed(buffer)
        statistics.message_count, statistics.message_start_time, statistics.message_end_time = count, start, end
        chunk.num_messages, chunk.message_start_time, chunk.message_end_time = n, chunk_start, chunk_end

    return append, append_many


LZ4_BLOCK = 64 * 1024  # lz4.frame's default block size (mcap compresses with its defaults)
PIECE = 16 * 1024  # bytes fed to the compressor at a time: below a block, so every block is compressed whole


class _SplitChunk:
    """The open chunk's lz4 frame and CRC, computed as it grows; installed as the Writer's chunk close
    (mcap 1.6's `__finalize_chunk`, whose records it writes the same) where the Writer compresses with
    lz4 and keeps the private state it needs, else `installed` is False and the Writer's close stays."""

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
            writer._Writer__finalize_chunk = self.close
        self._reset()

    def _reset(self) -> None:
        self.fed, self.crc, self.compressor, self.parts = 0, 0, None, []

    def feed(self, buffer: BytesIO) -> None:
        """Compress and checksum what the chunk gained since the last call (only past one block)."""
        end = buffer.tell()
        if self.compressor is None:
            self.compressor = lz4.frame.LZ4FrameCompressor()
            self.compressor.begin()  # without the size: the close writes the header (`_frame`)
        with buffer.getbuffer() as view:
            for at in range(self.fed, end, PIECE):
                piece = view[at:min(at + PIECE, end)]
                self.crc = zlib.crc32(piece, self.crc)
                if out := self.compressor.compress(piece):
                    self.parts.append(out)
                piece.release()
        self.fed = end

    def _frame(self, data_size: int) -> bytes:
        """The whole lz4 frame of the chunk fed so far (`feed`), as `lz4.frame.compress` makes it."""
        self.parts.append(self.compressor.flush())
        return lz4.frame.LZ4FrameCompressor().begin(data_size) + b"".join(self.parts)

    def close(self) -> None:
        """mcap's chunk close (its records, indexes and statistics), with the chunk's frame and CRC
        mostly computed already."""
        chunk, records = self.chunk, self.records
        if chunk.num_messages == 0:
            return
        self.statistics.chunk_count += 1
        buffer = chunk.record_writer._buffer
        size = buffer.tell()
        if size > LZ4_BLOCK:
            self.feed(buffer)
            compressed, crc = self._frame(size), self.crc
        else:  # one block: lz4's one-shot frame of it is not the streamed one
            data = buffer.getvalue()
            compressed, crc = lz4.frame.compress(data), zlib.crc32(data)
        chunk.record_writer._buffer = BytesIO()  # what `chunk.end()` leaves, without its copy of the data
        self._reset()
        record = Chunk(compression="lz4", data=compressed, message_start_time=chunk.message_start_time,
                       message_end_time=chunk.message_end_time, uncompressed_crc=crc if self.crcs else 0,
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
            for channel_id, message_index in chunk.message_indices.items():
                index.message_index_offsets[channel_id] = indexes_start + records.count
                message_index.write(records)
        index.message_index_length = records.count
        self.write_out()
        self.writer._Writer__chunk_indices.append(index)
        chunk.reset()
