"""Fast reading of geometry_msgs/msg/PoseStamped from MCAP files into numpy arrays.

The file is walked record by record (streaming: one chunk in memory at a time, only float
arrays kept). Inside a decompressed chunk, runs of message records of equal size are found with
one vectorised comparison of their 9-byte record headers, and their CDR payloads are decoded
with fixed offsets (the pose follows the frame_id string, 8-aligned). Lone records are gathered
and decoded the same way, grouped by size. Chunks the summary index shows to hold none of the
topic's messages are skipped without decompressing them.

Anything this decoder does not recognise (other schemas, other encapsulations, sizes that do not
match the PoseStamped layout) makes :func:`read_pose_stamped` return None, so the caller can use
the general rosbags reader instead. Damaged files raise :class:`McapFormatError`.

MCAP format reference: https://mcap.dev/spec. No rclpy here.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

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
    return bytes(buf[at + 4:at + 4 + size]).decode(), at + 4 + size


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


class _Decoder:
    """Accumulates the poses of one topic over the records of an MCAP file."""

    def __init__(self, topic: str, where: str) -> None:
        self.topic = topic
        self.where = where
        self.schemas: dict[int, tuple[str, str]] = {}
        self.wanted: set[int] = set()
        self.frame: bytes | None = None
        self.parts: list[RawPoses] = []
        # True once the summary listed the channels: message indexes can then replace walking.
        self.channels_known = False

    def schema(self, body: bytes | memoryview) -> None:
        (schema_id,) = _U16.unpack_from(body, 0)
        name, at = _string(body, 2)
        encoding, _ = _string(body, at)
        self.schemas[schema_id] = (name, encoding)

    def channel(self, body: bytes | memoryview) -> None:
        channel_id, schema_id = struct.unpack_from('<HH', body, 0)
        topic, at = _string(body, 4)
        if topic != self.topic:
            return
        encoding, _ = _string(body, at)
        if self.schemas.get(schema_id, ('', ''))[0] != POSE_STAMPED or encoding != 'cdr':
            raise _UnsupportedError
        self.wanted.add(channel_id)

    def chunk(self, records: bytes | memoryview, index: dict[int, list[bytes]],
              indexed: bool) -> None:
        """Decode one chunk's records, through its message indexes when they can be trusted.

        ``index`` maps wanted channel ids to the entry arrays of the message index records that
        followed the chunk; ``indexed`` says such records exist for this chunk at all.
        """
        if indexed and self.channels_known:
            if not index:
                return  # the index lists no message of the topic in this chunk
            offsets = np.sort(np.concatenate(
                [np.frombuffer(entries, dtype='<u8').reshape(-1, 2)[:, 1]
                 for parts in index.values() for entries in parts]).astype(np.int64))
            if len(offsets) > 1 and np.any(offsets[1:] == offsets[:-1]):
                offsets = np.unique(offsets)
            if self._decode_offsets(np.frombuffer(records, dtype=np.uint8), offsets):
                return
        self.records(records)

    def records(self, buf: bytes | memoryview) -> None:
        """Walk one block of records (a chunk's content, or top-level messages)."""
        u8 = np.frombuffer(buf, dtype=np.uint8)
        end = len(u8)
        pos = 0
        runs: list[np.ndarray] = []
        singles: list[int] = []
        while pos < end:
            if pos + 9 > end:
                raise McapFormatError(f'record header cut off at chunk offset {pos}')
            op, length = _RECORD_HEAD.unpack_from(buf, pos)
            stop = pos + 9 + length
            if stop > end:
                raise McapFormatError(f'record at chunk offset {pos} runs past the chunk end')
            if op == OP_MESSAGE:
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
            self._decode_offsets(u8, np.sort(offsets), checked=True)

    def _decode_offsets(self, u8: np.ndarray, offsets: np.ndarray, *,
                        checked: bool = False) -> bool:
        """Decode the message records starting at ``offsets`` (sorted) that are on the topic.

        Unless ``checked`` (offsets found by walking), offsets come from an index: they are
        verified to be in-bounds message records of the topic, and False is returned if not.
        """
        end = len(u8)
        if not len(offsets):
            return True
        if not checked and (offsets[0] < 0 or offsets[-1] + PAYLOAD_AT > end
                            or np.any(u8[offsets] != OP_MESSAGE)):
            return False
        sizes = _every_byte(u8, '<u8')[offsets + 1].astype(np.int64) + 9
        channels = _every_byte(u8, '<u2')[offsets + CHANNEL_AT]
        mine = np.isin(channels, np.fromiter(self.wanted, dtype=np.uint16, count=len(self.wanted)))
        if not checked and (not mine.all() or np.any(offsets + sizes > end)):
            return False
        if not mine.all():
            offsets, sizes = offsets[mine], sizes[mine]
        if len(offsets):
            self.parts.append(self._decode(u8, offsets, sizes))
        return True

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


def _read_summary(stream: object, summary_start: int, summary_end: int,
                  decoder: _Decoder) -> set[int]:
    """Learn schemas and channels from the summary; return chunks holding none of the topic.

    The returned start offsets are chunks whose message index lists other channels only.
    """
    stream.seek(summary_start)  # type: ignore[attr-defined]
    summary = stream.read(summary_end - summary_start)  # type: ignore[attr-defined]
    chunk_channels: list[tuple[int, set[int]]] = []
    have_channels = False
    pos = 0
    while pos + 9 <= len(summary):
        op, length = _RECORD_HEAD.unpack_from(summary, pos)
        body = summary[pos + 9:pos + 9 + length]
        if op == OP_SCHEMA:
            decoder.schema(body)
        elif op == OP_CHANNEL:
            have_channels = True
            decoder.channel(body)
        elif op == OP_CHUNK_INDEX:
            (chunk_start,) = _U64.unpack_from(body, 16)
            (map_size,) = _U32.unpack_from(body, 32)
            ids = {entry[0] for entry in struct.iter_unpack('<HQ', body[36:36 + map_size])}
            chunk_channels.append((chunk_start, ids))
        pos += 9 + length
    if not have_channels:
        return set()
    decoder.channels_known = True
    # Chunks without message indexes (empty id set) are always read.
    return {start for start, ids in chunk_channels if ids and not ids & decoder.wanted}


def read_pose_stamped(path: Path, topic: str, where: str) -> RawPoses | None:
    """Read every PoseStamped message of ``topic`` in the MCAP file ``path``.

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
        Truncated or corrupt file.
    RecordingError
        header.frame_id changes within the topic.
    """
    decoder = _Decoder(topic, where)
    try:
        with path.open('rb') as stream:
            file_size = path.stat().st_size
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
            data_end = summary_start or file_size - FOOTER_SIZE
            skip = (_read_summary(stream, summary_start, file_size - FOOTER_SIZE, decoder)
                    if summary_start else set())
            _walk_data_section(stream, decoder, data_end, skip)
    except _UnsupportedError:
        return None
    except struct.error as err:
        raise McapFormatError(f'corrupt record: {err}') from err
    if decoder.parts and decoder.frame is None:  # pragma: no cover - decode sets the frame
        raise McapFormatError('decoded poses without a frame')
    if len(decoder.parts) == 1:
        return decoder.parts[0]
    return concatenate(decoder.parts, decoder._frame_name())


def _walk_data_section(stream: object, decoder: _Decoder, data_end: int, skip: set[int]) -> None:
    read = stream.read  # type: ignore[attr-defined]
    seek = stream.seek  # type: ignore[attr-defined]
    seek(8)
    pos = 8
    pending = bytearray()
    # A chunk is decoded once the message index records that follow it have been seen.
    chunk: bytes | memoryview | None = None
    index: dict[int, list[bytes]] = {}
    indexed = False
    while pos < data_end:
        head = read(9)
        if len(head) < 9:
            raise McapFormatError(f'record header cut off at file offset {pos}: truncated')
        op, length = _RECORD_HEAD.unpack(head)
        stop = pos + 9 + length
        if stop > data_end:
            raise McapFormatError(f'record at file offset {pos} runs past the data section: '
                                  'truncated or corrupt')
        if op == OP_MESSAGE_INDEX and chunk is not None:
            indexed = True
            body = read(length)
            (channel_id,) = _U16.unpack_from(body, 0)
            if channel_id in decoder.wanted:
                (size,) = _U32.unpack_from(body, 2)
                index.setdefault(channel_id, []).append(body[6:6 + size])
            pos = stop
            continue
        if chunk is not None:
            decoder.chunk(chunk, index, indexed)
            chunk, index, indexed = None, {}, False
        if op == OP_CHUNK and pos not in skip:
            body = read(length)
            if len(body) != length:
                raise McapFormatError(f'chunk at file offset {pos} cut off: truncated')
            chunk = _chunk_records(body)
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
    if chunk is not None:
        decoder.chunk(chunk, index, indexed)
    if pending:
        decoder.records(bytes(pending))
