"""Fast reading of geometry_msgs/msg/PoseStamped from MCAP files into numpy arrays.

The file is walked record by record (streaming: one chunk in memory at a time, only float
arrays kept). Inside a decompressed chunk, runs of message records of equal size are found with
one vectorised comparison of their 9-byte record headers, and their CDR payloads are decoded
with fixed offsets (the pose follows the frame_id string, 8-aligned). Lone records are gathered
and decoded the same way, grouped by size. Chunks the summary index shows to hold none of the
topic's messages are skipped without decompressing them, but only when the summary's CRC is set
and matches. Message index records are never used (the chunk CRC does not cover them): every
chunk read is walked, and the count found is compared with the summary's statistics.

:func:`scan_messages` walks the whole data section the same way for any message type, without
trusting an index, so that what the rosbags reader returns can be checked against it.

Anything this decoder does not recognise (other schemas, other encapsulations, sizes that do not
match the PoseStamped layout) makes :func:`read_pose_stamped` return None, so the caller can use
the general rosbags reader instead. Damaged files raise :class:`McapFormatError`.

MCAP format reference: https://mcap.dev/spec. No rclpy here.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import zstandard
from lz4.frame import decompress as lz4_decompress

from stable_vf_ros.recordings.samples import RawPoses, RecordingError, concatenate

MAGIC = b'\x89MCAP0\r\n'
FOOTER_SIZE = 9 + 20 + len(MAGIC)
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_DATA_END = 0x0F
OP_STATISTICS = 0x0B
POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
#: Offsets inside a message record: opcode (1) + length (8) + channel (2) + sequence (4)
#: + log_time (8) + publish_time (8), then the CDR payload.
CHANNEL_AT = 9
LOG_TIME_AT = 15
PAYLOAD_AT = 31
CDR_LE = (0x00, 0x01)
PENDING_LIMIT = 1 << 20

_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
_RECORD_HEAD = struct.Struct('<BQ')


class McapFormatError(ValueError):
    """The MCAP file is truncated or corrupt (message without the file name)."""


class _UnsupportedError(Exception):
    """Not a layout this decoder handles: use the general reader."""


def _string(buf: bytes | memoryview, at: int) -> tuple[str, int]:
    (size,) = _U32.unpack_from(buf, at)
    if at + 4 + size > len(buf):
        raise McapFormatError('a string field runs past the end of its record: corrupt')
    try:
        return bytes(buf[at + 4:at + 4 + size]).decode(), at + 4 + size
    except UnicodeDecodeError as err:
        raise McapFormatError(f'a string field is not UTF-8: corrupt ({err})') from err


def _end_of_sized(buf: bytes | memoryview, at: int) -> int:
    """Return where the u32-length-prefixed field at ``at`` ends (checked against ``buf``)."""
    (size,) = _U32.unpack_from(buf, at)
    if at + 4 + size > len(buf):
        raise McapFormatError('a field runs past the end of its record: corrupt')
    return at + 4 + size


def _parse_schema(body: bytes | memoryview) -> tuple[int, str, str]:
    """Return ``(id, name, encoding)`` of a Schema record body whose fields fill it exactly."""
    (schema_id,) = _U16.unpack_from(body, 0)
    name, at = _string(body, 2)
    encoding, at = _string(body, at)
    if _end_of_sized(body, at) != len(body):
        raise McapFormatError(f'schema record {schema_id} does not match its length: corrupt')
    return schema_id, name, encoding


def _parse_channel(body: bytes | memoryview) -> tuple[int, int, str, str]:
    """Return ``(id, schema id, topic, encoding)`` of a Channel record body, checked."""
    channel_id, schema_id = struct.unpack_from('<HH', body, 0)
    topic, at = _string(body, 4)
    encoding, at = _string(body, at)
    if _end_of_sized(body, at) != len(body):
        raise McapFormatError(f'channel record {channel_id} does not match its length: corrupt')
    return channel_id, schema_id, topic, encoding


def _run_length(u8: np.ndarray, start: int, stride: int, end: int) -> int:
    """Return how many consecutive records from ``start`` share the first one's 9-byte header."""
    max_count = (end - start) // stride
    # Zero-copy view of the 9-byte head of each would-be record of this size.
    heads = np.lib.stride_tricks.as_strided(u8[start:], shape=(max_count, 9),
                                            strides=(stride, 1), writeable=False)
    first = heads[0]
    count, window = 2, 64
    while count < max_count:
        upper = min(max_count, count + window)
        same = np.all(heads[count:upper] == first, axis=1)
        if not same.all():
            return count + int(np.argmin(same))
        count, window = upper, window * 4
    return count


def _every_byte(u8: np.ndarray, dtype: str) -> np.ndarray:
    """Return a zero-copy view of ``u8`` holding a ``dtype`` value starting at every byte.

    Indexing it with byte offsets gathers unaligned fields without copying whole records.
    """
    itemsize = np.dtype(dtype).itemsize
    return np.ndarray(shape=(max(0, len(u8) - itemsize + 1),), dtype=dtype, buffer=u8,
                      strides=(1,))


def _define(table: dict[int, tuple[Any, ...]], key: int, value: tuple[Any, ...],
            what: str) -> None:
    """Record a schema / channel definition; a conflicting redefinition is damage."""
    previous = table.setdefault(key, value)
    if previous != value:
        raise McapFormatError(f'{what} {key} is defined twice differently ({previous[0]!r} and '
                              f'{value[0]!r}): corrupt')


def _record_head(buf: bytes | memoryview, pos: int, end: int) -> tuple[int, int, int]:
    """Opcode, length and end of the record at ``pos`` of a chunk's content of ``end`` bytes."""
    if pos + 9 > end:
        raise McapFormatError(f'record header cut off at chunk offset {pos}')
    op, length = _RECORD_HEAD.unpack_from(buf, pos)
    stop = pos + 9 + length
    if stop > end:
        raise McapFormatError(f'record at chunk offset {pos} runs past the chunk end')
    return int(op), int(length), stop


class _Definitions:
    """The schema and channel records seen so far, by id.

    A redefinition that differs (a summary that disagrees with the data section) is damage.
    """

    def __init__(self) -> None:
        self.schemas: dict[int, tuple[str, str]] = {}
        self.definitions: dict[int, tuple[str, int, str]] = {}

    def schema(self, body: bytes | memoryview) -> None:
        schema_id, name, encoding = _parse_schema(body)
        _define(self.schemas, schema_id, (name, encoding), 'schema')

    def define_channel(self, body: bytes | memoryview) -> tuple[int, str, str, str]:
        """Record a channel; return its id, topic, schema name and message encoding."""
        channel_id, schema_id, topic, encoding = _parse_channel(body)
        _define(self.definitions, channel_id, (topic, schema_id, encoding), 'channel')
        return channel_id, topic, self.schemas.get(schema_id, ('', ''))[0], encoding


class _Decoder(_Definitions):
    """Accumulates the poses of one topic over the records of an MCAP file."""

    def __init__(self, topic: str, where: str) -> None:
        super().__init__()
        self.topic = topic
        self.where = where
        self.wanted: set[int] = set()
        self.frame: bytes | None = None
        self.parts: list[RawPoses] = []
        # Messages of the wanted channels found, to compare with the summary's statistics.
        self.count = 0

    def channel(self, body: bytes | memoryview) -> None:
        channel_id, topic, schema_name, encoding = self.define_channel(body)
        if topic != self.topic:
            return
        if schema_name != POSE_STAMPED or encoding != 'cdr':
            raise _UnsupportedError
        self.wanted.add(channel_id)

    def chunk(self, records: bytes | memoryview) -> None:
        """Decode one chunk's records by walking them.

        The chunk's message index records are not used: the chunk CRC does not cover them, so
        a damaged index would silently hide messages. The records themselves are CRC-checked.
        """
        self.records(records)

    def records(self, buf: bytes | memoryview) -> None:
        """Walk one block of records (a chunk's content, or top-level messages)."""
        u8 = np.frombuffer(buf, dtype=np.uint8)
        end = len(u8)
        pos = 0
        runs: list[np.ndarray] = []
        singles: list[int] = []
        while pos < end:
            op, length, stop = _record_head(buf, pos, end)
            if op == OP_MESSAGE:
                if length < PAYLOAD_AT - 9:
                    raise McapFormatError(f'message record at chunk offset {pos} is too short '
                                          f'({length} bytes)')
                stride = stop - pos
                if stop + 9 <= end and buf[stop:stop + 9] == buf[pos:pos + 9]:
                    count = _run_length(u8, pos, stride, end)
                    runs.append(pos + stride * np.arange(count, dtype=np.int64))
                    pos += stride * count
                    continue
                singles.append(pos)
            elif op == OP_SCHEMA:
                self.schema(buf[pos + 9:stop])
            elif op == OP_CHANNEL:
                self.channel(buf[pos + 9:stop])
            pos = stop
        offsets = np.concatenate([*runs, np.asarray(singles, dtype=np.int64)])
        if len(offsets):
            self._decode_offsets(u8, np.sort(offsets))

    def _decode_offsets(self, u8: np.ndarray, offsets: np.ndarray) -> None:
        """Decode the message records starting at ``offsets`` (sorted) that are on the topic."""
        if not len(offsets):
            return
        sizes = _every_byte(u8, '<u8')[offsets + 1].astype(np.int64) + 9
        channels = _every_byte(u8, '<u2')[offsets + CHANNEL_AT]
        mine = np.isin(channels, np.fromiter(self.wanted, dtype=np.uint16, count=len(self.wanted)))
        if not mine.all():
            offsets, sizes = offsets[mine], sizes[mine]
        if len(offsets):
            self.parts.append(self._decode(u8, offsets, sizes))
            self.count += len(offsets)

    def _decode(self, u8: np.ndarray, offsets: np.ndarray, sizes: np.ndarray) -> RawPoses:
        """Decode PoseStamped message records at ``offsets`` (k,) of sizes ``sizes`` (k,)."""
        if np.any(sizes < PAYLOAD_AT + 16):
            raise _UnsupportedError
        payload = offsets + PAYLOAD_AT
        if np.any(u8[payload] != CDR_LE[0]) or np.any(u8[payload + 1] != CDR_LE[1]):
            raise _UnsupportedError
        n_chars = _every_byte(u8, '<u4')[payload + 12].astype(np.int64)
        # The pose follows the string, 8-aligned relative to the payload after its 4-byte header.
        pose_at = payload + 4 + (12 + n_chars + 7) // 8 * 8
        if np.any(pose_at + 56 != offsets + sizes):
            raise _UnsupportedError
        first = int(n_chars[0])
        frames = u8[(payload + 16)[:, None] + np.arange(first)] if np.all(
            n_chars == first) else None
        if self.frame is None:
            self.frame = u8[payload[0] + 16:payload[0] + 16 + first].tobytes()
        reference = np.frombuffer(self.frame, dtype=np.uint8)
        if frames is None or len(reference) != first or np.any(frames != reference):
            self._frame_mismatch(u8, offsets, payload, n_chars)
        seconds = _every_byte(u8, '<i4')[payload + 4].astype(np.int64)
        nanos = _every_byte(u8, '<u4')[payload + 8].astype(np.int64)
        log_time = _every_byte(u8, '<u8')[offsets + LOG_TIME_AT].astype(np.int64)
        doubles = _every_byte(u8, '<f8')
        values = np.column_stack([doubles[pose_at + 8 * field] for field in range(7)])
        return RawPoses(seconds * 1_000_000_000 + nanos, log_time, values[:, :3], values[:, 3:],
                        self._frame_name())

    def _frame_name(self) -> str:
        return (self.frame or b'\x00')[:-1].decode(errors='replace')

    def _frame_mismatch(self, u8: np.ndarray, offsets: np.ndarray, payload: np.ndarray,
                        n_chars: np.ndarray) -> None:
        expected = self.frame or b''
        for index in range(len(offsets)):
            start = int(payload[index]) + 16
            found = u8[start:start + int(n_chars[index])].tobytes()
            if found != expected:
                log_time = int(_every_byte(u8, '<u8')[offsets[index] + LOG_TIME_AT])
                raise RecordingError(
                    f'{self.where}: header.frame_id changes within the topic: '
                    f'{expected[:-1].decode(errors="replace")!r} before, '
                    f'{found[:-1].decode(errors="replace")!r} at receive time '
                    f'{log_time / 1e9:.6f} s')


def _decompress(compression: str, data: bytes | memoryview, size: int) -> bytes | memoryview:
    if compression == '':
        return data
    if compression == 'zstd':
        # max_output_size: writers need not store the content size in the zstd frame.
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == 'lz4':
        return lz4_decompress(data)
    raise McapFormatError(f'unsupported chunk compression {compression!r}')


def _chunk_records(body: bytes) -> bytes | memoryview:
    """Return the decompressed, checked records of a chunk record body."""
    _, _, uncompressed_size, crc = struct.unpack_from('<QQQI', body, 0)
    compression, at = _string(body, 28)
    (compressed_size,) = _U64.unpack_from(body, at)
    data = memoryview(body)[at + 8:at + 8 + compressed_size]
    if len(data) != compressed_size:
        raise McapFormatError('chunk data cut off')
    try:
        records = _decompress(compression, data, uncompressed_size)
    except (zstandard.ZstdError, RuntimeError) as err:
        raise McapFormatError(f'chunk does not decompress ({compression}): {err}') from err
    if len(records) != uncompressed_size:
        raise McapFormatError(f'chunk decompresses to {len(records)} bytes, '
                              f'index says {uncompressed_size}')
    if crc and zlib.crc32(records) != crc:
        raise McapFormatError('chunk checksum mismatch')
    return records




@dataclass
class Summary:
    """What the summary section says, trusted only as far as its CRC allows.

    Attributes
    ----------
    verified : bool
        The footer's summary CRC is set and matches: the chunk index may be used to skip chunks.
    chunk_channels : list of (int, set of int)
        Start offset of every chunk and the channels its message indexes list.
    channel_counts : dict, optional
        Messages per channel id from the Statistics record (None without one).
    channels : dict
        ``{channel id: (topic, schema id, message encoding)}`` of the summary's channel records
        (filled only when no decoder takes them).
    """

    verified: bool = False
    chunk_channels: list[tuple[int, set[int]]] = field(default_factory=list)
    channel_counts: dict[int, int] | None = None
    channels: dict[int, tuple[str, int, str]] = field(default_factory=dict)


def _read_summary(stream: BinaryIO, summary_start: int, footer: bytes, footer_at: int,
                  decoder: _Decoder | None) -> Summary:
    """Parse the summary section (schemas and channels go to ``decoder``)."""
    stream.seek(summary_start)
    summary = stream.read(footer_at - summary_start)
    (summary_crc,) = _U32.unpack_from(footer, 25)
    result = Summary(verified=bool(summary_crc)
                     and zlib.crc32(footer[:25], zlib.crc32(summary)) == summary_crc)
    pos = 0
    while pos + 9 <= len(summary):
        op, length = _RECORD_HEAD.unpack_from(summary, pos)
        body = summary[pos + 9:pos + 9 + length]
        if op == OP_SCHEMA and decoder is not None:
            decoder.schema(body)
        elif op == OP_CHANNEL and decoder is not None:
            decoder.channel(body)
        elif op == OP_CHUNK_INDEX:
            (chunk_start,) = _U64.unpack_from(body, 16)
            (map_size,) = _U32.unpack_from(body, 32)
            ids = {entry[0] for entry in struct.iter_unpack('<HQ', body[36:36 + map_size])}
            result.chunk_channels.append((chunk_start, ids))
        elif op == OP_CHANNEL and decoder is None:
            channel_id, schema_id, topic, encoding = _parse_channel(body)
            result.channels[channel_id] = (topic, schema_id, encoding)
        elif op == OP_STATISTICS:
            (map_size,) = _U32.unpack_from(body, 42)
            result.channel_counts = dict(struct.iter_unpack('<HQ', body[46:46 + map_size]))
        pos += 9 + length
    return result


def _open_mcap(stream: BinaryIO, file_size: int) -> tuple[int, bytes]:
    """Check magic and footer; return ``(summary_start or 0, footer bytes)``."""
    if stream.read(8) != MAGIC:
        raise McapFormatError('not an MCAP file (bad magic)')
    if file_size < 8 + FOOTER_SIZE:
        raise McapFormatError('file too short for an MCAP footer: truncated')
    stream.seek(file_size - FOOTER_SIZE)
    footer = stream.read(FOOTER_SIZE)
    if footer[-8:] != MAGIC or footer[0] != 0x02:
        raise McapFormatError('no MCAP footer at the end of the file: truncated or '
                              'still being written')
    (summary_start,) = _U64.unpack_from(footer, 9)
    if summary_start and not 8 <= summary_start <= file_size - FOOTER_SIZE:
        raise McapFormatError(f'footer points to a summary at {summary_start}, outside '
                              'the file: corrupt')
    return summary_start, footer


def read_pose_stamped(path: Path, topic: str, where: str) -> RawPoses | None:
    """Read every PoseStamped message of ``topic`` in the MCAP file ``path``.

    Chunks are decoded by walking their (CRC-checked) records, never through the message
    indexes; the summary's chunk index is used to skip chunks only when the summary CRC is set
    and matches. When the summary has statistics, the number of messages found must match them.

    Parameters
    ----------
    path : Path
        A ``.mcap`` file (bare, or the storage file of a rosbag2 directory).
    topic : str
        Topic name.
    where : str
        Prefix for data errors (file and topic), e.g. when the frame changes.

    Returns
    -------
    RawPoses or None
        Samples in file order; None when the file holds something this decoder does not handle
        (then read it with rosbags).

    Raises
    ------
    McapFormatError
        Truncated or corrupt file, or fewer / more messages than the summary counts.
    RecordingError
        header.frame_id changes within the topic.
    """
    decoder = _Decoder(topic, where)
    try:
        with path.open('rb') as stream:
            file_size = path.stat().st_size
            summary_start, footer = _open_mcap(stream, file_size)
            footer_at = file_size - FOOTER_SIZE
            summary = (_read_summary(stream, summary_start, footer, footer_at, decoder)
                       if summary_start else Summary())
            skip: set[int] = set()
            if summary.verified and decoder.wanted:
                # Chunks without message indexes (empty id set) are always read.
                skip = {start for start, ids in summary.chunk_channels
                        if ids and not ids & decoder.wanted}
            _walk_data_section(stream, decoder, summary_start or footer_at, skip)
    except _UnsupportedError:
        return None
    except struct.error as err:
        raise McapFormatError(f'corrupt record: {err}') from err
    if summary.channel_counts is not None and decoder.wanted:
        expected = sum(summary.channel_counts.get(channel, 0) for channel in decoder.wanted)
        if expected != decoder.count:
            raise McapFormatError(
                f'the summary statistics count {expected} messages on {topic}, the data section '
                f'holds {decoder.count}: records lost or the summary is damaged')
    if decoder.parts and decoder.frame is None:  # pragma: no cover - decode sets the frame
        raise McapFormatError('decoded poses without a frame')
    if len(decoder.parts) == 1:
        return decoder.parts[0]
    return concatenate(decoder.parts, decoder._frame_name())


def _walk_data_section(stream: BinaryIO, decoder: _Decoder, data_end: int,
                       skip: set[int]) -> None:
    read = stream.read
    seek = stream.seek
    seek(8)
    pos = 8
    pending = bytearray()
    while pos < data_end:
        head = read(9)
        if len(head) < 9:
            raise McapFormatError(f'record header cut off at file offset {pos}: truncated')
        op, length = _RECORD_HEAD.unpack(head)
        stop = pos + 9 + length
        if stop > data_end:
            raise McapFormatError(f'record at file offset {pos} runs past the data section: '
                                  'truncated or corrupt')
        if op == OP_CHUNK and pos not in skip:
            body = read(length)
            if len(body) != length:
                raise McapFormatError(f'chunk at file offset {pos} cut off: truncated')
            decoder.chunk(_chunk_records(body))
        elif op == OP_MESSAGE:
            pending += head
            pending += read(length)
            if len(pending) > PENDING_LIMIT:
                decoder.records(bytes(pending))
                pending.clear()
        elif op == OP_SCHEMA:
            decoder.schema(read(length))
        elif op == OP_CHANNEL:
            decoder.channel(read(length))
        elif op == OP_DATA_END:
            break
        else:
            seek(length, 1)
        pos = stop
    if pending:
        decoder.records(bytes(pending))


@dataclass
class ScanResult:
    """Every message of an MCAP file found by walking its data section (no index used).

    Attributes
    ----------
    topics : dict
        ``{topic: set of (schema name, message encoding)}`` of every channel record seen.
    digests : dict
        ``{topic: [(log_time, crc32 of the payload), ...]}`` in file order, for the topics
        asked for.
    messages : dict
        ``{topic: [(log_time, payload), ...]}`` in file order when payloads were kept.
    counts : dict
        ``{(topic, schema name): number of messages}`` of every channel record seen.
    """

    topics: dict[str, set[tuple[str, str]]] = field(default_factory=dict)
    digests: dict[str, list[tuple[int, int]]] = field(default_factory=dict)
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)
    counts: dict[tuple[str, str], int] = field(default_factory=dict)


class _Scanner(_Definitions):
    """Walks records for :func:`scan_messages`."""

    def __init__(self, topics: set[str] | None, keep: bool) -> None:
        super().__init__()
        self.wanted_topics = topics
        self.keep = keep
        self.channels: dict[int, tuple[str, str, str]] = {}
        self.counts: dict[int, int] = {}
        self.result = ScanResult()

    def channel(self, body: bytes | memoryview) -> None:
        channel_id, topic, schema_name, encoding = self.define_channel(body)
        self.channels[channel_id] = (topic, schema_name, encoding)

    def message(self, buf: bytes | memoryview, at: int, length: int, where: str) -> None:
        if length < PAYLOAD_AT - 9:
            raise McapFormatError(f'message record at {where} offset {at} is too short '
                                  f'({length} bytes)')
        (channel_id,) = _U16.unpack_from(buf, at + CHANNEL_AT)
        (log_time,) = _U64.unpack_from(buf, at + LOG_TIME_AT)
        self.counts[channel_id] = self.counts.get(channel_id, 0) + 1
        channel = self.channels.get(channel_id)
        if channel is None:
            raise McapFormatError(f'message at {where} offset {at} on channel {channel_id}, '
                                  'which no earlier channel record defines')
        topic = channel[0]
        if self.wanted_topics is None or topic in self.wanted_topics:
            payload = bytes(buf[at + PAYLOAD_AT:at + 9 + length])
            self.result.digests.setdefault(topic, []).append((log_time, zlib.crc32(payload)))
            if self.keep:
                self.result.messages.setdefault(topic, []).append((log_time, payload))

    def records(self, buf: bytes | memoryview) -> None:
        pos, end = 0, len(buf)
        while pos < end:
            op, length, stop = _record_head(buf, pos, end)
            if op == OP_MESSAGE:
                self.message(buf, pos, length, 'chunk')
            elif op == OP_SCHEMA:
                self.schema(buf[pos + 9:stop])
            elif op == OP_CHANNEL:
                self.channel(buf[pos + 9:stop])
            elif op == OP_CHUNK:
                raise McapFormatError(f'chunk inside a chunk at chunk offset {pos}')
            pos = stop


def scan_messages(path: Path, topics: set[str] | None = None, *,
                  keep: bool = False) -> ScanResult:
    """Walk the whole data section of an MCAP file without using any index.

    Every chunk is decompressed and its CRC checked, the data section CRC is checked when the
    file has one, and the number of messages per channel is compared with the summary's
    statistics when the file has them.

    Parameters
    ----------
    path : Path
        MCAP file.
    topics : set of str, optional
        Topics to digest (None: all).
    keep : bool
        Also keep the payloads of those topics.

    Returns
    -------
    ScanResult

    Raises
    ------
    McapFormatError
        Truncated or corrupt file, checksum mismatch, messages the statistics do not count.
    """
    scanner = _Scanner(topics, keep)
    try:
        with path.open('rb') as stream:
            file_size = path.stat().st_size
            summary_start, footer = _open_mcap(stream, file_size)
            footer_at = file_size - FOOTER_SIZE
            data_end = summary_start or footer_at
            stream.seek(8)
            pos = 8
            crc = zlib.crc32(MAGIC)
            while pos < data_end:
                head = stream.read(9)
                if len(head) < 9:
                    raise McapFormatError(f'record header cut off at file offset {pos}')
                op, length = _RECORD_HEAD.unpack(head)
                stop = pos + 9 + length
                if stop > data_end:
                    raise McapFormatError(f'record at file offset {pos} runs past the data '
                                          'section: truncated or corrupt')
                body = stream.read(length)
                if op == OP_DATA_END:
                    (stored,) = _U32.unpack_from(body, 0) if length >= 4 else (0,)
                    if stored and stored != crc:
                        raise McapFormatError('data section checksum mismatch')
                    break
                crc = zlib.crc32(body, zlib.crc32(head, crc))
                if op == OP_CHUNK:
                    scanner.records(_chunk_records(body))
                elif op == OP_MESSAGE:
                    scanner.message(head + body, 0, length, 'file')
                elif op == OP_SCHEMA:
                    scanner.schema(body)
                elif op == OP_CHANNEL:
                    scanner.channel(body)
                pos = stop
            summary = (_read_summary(stream, summary_start, footer, footer_at, None)
                       if summary_start else Summary())
            statistics = summary.channel_counts
            for channel_id, definition in summary.channels.items():
                # The summary repeats the data section's channels: any difference is damage.
                _define(scanner.definitions, channel_id, definition, 'channel')
    except struct.error as err:
        raise McapFormatError(f'corrupt record: {err}') from err
    except UnicodeDecodeError as err:
        raise McapFormatError(f'corrupt string in a record: {err}') from err
    if statistics is not None:
        for channel_id in set(statistics) | set(scanner.counts):
            if statistics.get(channel_id, 0) != scanner.counts.get(channel_id, 0):
                raise McapFormatError(
                    f'the summary statistics count {statistics.get(channel_id, 0)} messages on '
                    f'channel {channel_id}, the data section holds '
                    f'{scanner.counts.get(channel_id, 0)}: records lost or the summary is damaged')
    result = scanner.result
    for channel_id, (topic, schema_name, encoding) in scanner.channels.items():
        result.topics.setdefault(topic, set()).add((schema_name, encoding))
        result.counts[topic, schema_name] = (result.counts.get((topic, schema_name), 0)
                                             + scanner.counts.get(channel_id, 0))
    return result


def summary_lists_channels(path: Path) -> bool:
    """Return whether the file's summary section holds channel records (readers use them).

    False for files without a summary, or whose summary omits channels (written without
    repeated channels): their topics can only be learned by walking the data section.
    """
    try:
        with path.open('rb') as stream:
            file_size = path.stat().st_size
            summary_start, _ = _open_mcap(stream, file_size)
            if not summary_start:
                return False
            stream.seek(summary_start)
            summary = stream.read(file_size - FOOTER_SIZE - summary_start)
    except (OSError, McapFormatError):
        return False
    pos = 0
    while pos + 9 <= len(summary):
        op, length = _RECORD_HEAD.unpack_from(summary, pos)
        if op == OP_CHANNEL:
            return True
        pos += 9 + length
    return False
