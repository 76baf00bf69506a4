"""Walk a ROS 1 bag's records (chunks included) without its index, to check what rosbags reads.

rosbags reads ROS 1 bags through their index (chunk infos, index data, the connection records
after the chunks), which no checksum covers. :func:`scan_messages` walks every record instead
and returns, per topic, the receive time and payload CRC of each message, so that the reader can
refuse a bag whose index disagrees with its data. Format: http://wiki.ros.org/Bags/Format/2.0.
No rclpy here.
"""

from __future__ import annotations

import bz2
import struct
import zlib
from pathlib import Path

from lz4.frame import decompress as lz4_decompress

MAGIC = b'#ROSBAG V2.0\n'
OP_MESSAGE = b'\x02'
OP_CHUNK = b'\x05'
OP_CONNECTION = b'\x07'


class Ros1FormatError(ValueError):
    """The bag's records are damaged (message without the file name)."""


def _header(blob: bytes | memoryview) -> dict[str, bytes]:
    fields, pos = {}, 0
    while pos < len(blob):
        if pos + 4 > len(blob):
            raise Ros1FormatError('record header field cut off')
        (size,) = struct.unpack_from('<I', blob, pos)
        field = bytes(blob[pos + 4:pos + 4 + size])
        if len(field) != size or b'=' not in field:
            raise Ros1FormatError('malformed record header field')
        name, value = field.split(b'=', 1)
        fields[name.decode(errors='replace')] = value
        pos += 4 + size
    return fields


def _u32(fields: dict[str, bytes], name: str) -> int:
    value = fields.get(name, b'')
    if len(value) != 4:
        raise Ros1FormatError(f'record header field {name!r} missing or malformed')
    return int(struct.unpack('<I', value)[0])


class _Walker:
    def __init__(self, topics: set[str]) -> None:
        self.topics = topics
        self.connections: dict[int, str] = {}
        self.digests: dict[str, list[tuple[int, int]]] = {}

    def walk(self, blob: bytes | memoryview, nested: bool) -> None:
        pos = 0
        while pos < len(blob):
            if pos + 4 > len(blob):
                raise Ros1FormatError('record cut off')
            (header_size,) = struct.unpack_from('<I', blob, pos)
            header_end = pos + 4 + header_size
            if header_end + 4 > len(blob):
                raise Ros1FormatError('record header runs past the end: truncated or corrupt')
            fields = _header(blob[pos + 4:header_end])
            (data_size,) = struct.unpack_from('<I', blob, header_end)
            data = blob[header_end + 4:header_end + 4 + data_size]
            if len(data) != data_size:
                raise Ros1FormatError('record data runs past the end: truncated or corrupt')
            op = fields.get('op')
            if op == OP_CONNECTION:
                conn = _u32(fields, 'conn')
                topic = fields.get('topic', b'').decode(errors='replace')
                previous = self.connections.setdefault(conn, topic)
                if previous != topic:
                    raise Ros1FormatError(f'connection {conn} is defined twice differently '
                                          f'({previous!r} and {topic!r}): corrupt')
            elif op == OP_MESSAGE:
                conn = _u32(fields, 'conn')
                time = fields.get('time', b'')
                if len(time) != 8 or conn not in self.connections:
                    raise Ros1FormatError('message record without time or known connection')
                if (topic := self.connections[conn]) in self.topics:
                    sec, nsec = struct.unpack('<II', time)
                    self.digests.setdefault(topic, []).append(
                        (sec * 1_000_000_000 + nsec, zlib.crc32(data)))
            elif op == OP_CHUNK:
                if nested:
                    raise Ros1FormatError('chunk inside a chunk')
                self.walk(_decompress(fields, bytes(data)), True)
            pos = header_end + 4 + data_size


def _decompress(fields: dict[str, bytes], data: bytes) -> bytes:
    compression = fields.get('compression', b'')
    try:
        if compression == b'none':
            inner = data
        elif compression == b'bz2':
            inner = bz2.decompress(data)
        elif compression == b'lz4':
            inner = lz4_decompress(data)
        else:
            raise Ros1FormatError(f'unknown chunk compression {compression!r}')
    except (OSError, RuntimeError, ValueError) as err:
        raise Ros1FormatError(f'chunk does not decompress: {err}') from err
    if len(inner) != _u32(fields, 'size'):
        raise Ros1FormatError('chunk size does not match its header')
    return inner


def scan_messages(path: Path, topics: set[str]) -> dict[str, list[tuple[int, int]]]:
    """Return ``{topic: [(receive_ns, crc32 of the payload), ...]}`` by walking every record.

    Streams the file: one top-level record (a chunk at most) in memory at a time.

    Raises
    ------
    Ros1FormatError
        Damaged records, or a connection defined twice differently.
    """
    walker = _Walker(topics)
    size = path.stat().st_size
    try:
        with path.open('rb') as stream:
            if stream.read(len(MAGIC)) != MAGIC:
                raise Ros1FormatError('not a ROS 1 bag (bad magic)')
            pos = len(MAGIC)
            while pos < size:
                head = stream.read(4)
                (header_size,) = struct.unpack('<I', head)
                header = stream.read(header_size)
                (data_size,) = struct.unpack('<I', stream.read(4))
                if len(header) != header_size or pos + 8 + header_size + data_size > size:
                    raise Ros1FormatError('record runs past the end: truncated or corrupt')
                op = _header(header).get('op')
                if op in (OP_CHUNK, OP_CONNECTION, OP_MESSAGE):
                    record = head + header + struct.pack('<I', data_size) + stream.read(data_size)
                    walker.walk(record, False)
                else:
                    stream.seek(data_size, 1)
                pos += 8 + header_size + data_size
    except struct.error as err:
        raise Ros1FormatError(f'corrupt record: {err}') from err
    return walker.digests
