"""A message appended to an open mcap `Writer`'s chunk as one packed record, without mcap's per-message objects.

Why: mcap 1.6's `Writer.add_message` builds a `Message` dataclass, then writes its record field by
field through `RecordBuilder` (a struct.pack and a write per field, and a seek back to fill in the
length): about a dozen Python calls a message. The lockstep processes log 5-7 messages a step, so
that was the largest item of their idle-time log writing. Here the record's fixed part is one
`struct.pack` and the chunk's bookkeeping is done in place: the same bytes, the same message index,
statistics and chunk boundaries as `add_message` (`tests/test_mcap_log.py` compares the files byte
for byte), at a fraction of the calls.

It reaches into the Writer's private state (mcap 1.6: its statistics, chunk builder and chunk size);
on a Writer without them (another mcap version, or no chunking) `appender` returns the Writer's own
`add_message`, so a version change costs speed, never correctness.
"""

import struct
from collections.abc import Callable
from itertools import chain

from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import Writer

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


def appender(writer: Writer) -> Append:
    """`writer.add_message(channel_id, log_time, data, publish_time)` with sequence 0, as one packed record."""
    try:
        statistics = writer._Writer__statistics
        chunk = writer._Writer__chunk_builder
        chunk_size = writer._Writer__chunk_size
        finish_chunk = writer._Writer__finalize_chunk
        counts, indices = statistics.channel_message_counts, chunk.message_indices
        chunk.record_writer._buffer  # noqa: B018 -- the buffer appended to (checked here: private too)
    except AttributeError:  # another mcap, or a Writer without chunks (its chunk builder None)
        return writer.add_message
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

    return append
