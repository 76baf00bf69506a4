"""Independent readers for the recording fuzz tests: what a damaged file really holds.

Each returns the ``(receive_ns, payload)`` of every message on a topic, read without the
project's readers and without rosbags: the ``mcap`` library's streaming reader (which walks the
records and checks CRCs), plain SQL for rosbag2 sqlite3, and a record walk for ROS 1 bags
written here from the format description (http://wiki.ros.org/Bags/Format/2.0).
"""

from __future__ import annotations

import bz2
import pathlib
import sqlite3
import struct

ROS1_MAGIC = b'#ROSBAG V2.0\n'


def mcap_messages(path: pathlib.Path, topic: str) -> list[tuple[int, bytes]]:
    """Messages of ``topic`` found by streaming through an MCAP file (CRCs checked)."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    channels: dict[int, str] = {}
    found = []
    with path.open('rb') as stream:
        for record in StreamReader(stream, validate_crcs=True).records:
            if isinstance(record, Channel):
                channels[record.id] = record.topic
            elif isinstance(record, Message):
                if record.channel_id not in channels:
                    raise ValueError('message before its channel')
                if channels[record.channel_id] == topic:
                    found.append((record.log_time, bytes(record.data)))
    return found


def sqlite_messages(path: pathlib.Path, topic: str) -> list[tuple[int, bytes]]:
    """Messages of ``topic`` in a rosbag2 sqlite3 file, by plain SQL."""
    connection = sqlite3.connect(f'file:{path}?mode=ro', uri=True)
    try:
        rows = connection.execute(
            'SELECT messages.timestamp, messages.data FROM messages JOIN topics '
            'ON messages.topic_id = topics.id WHERE topics.name = ? ORDER BY messages.timestamp',
            (topic,)).fetchall()
    finally:
        connection.close()
    return [(int(stamp), bytes(data)) for stamp, data in rows]


def _ros1_header(blob: bytes) -> dict[str, bytes]:
    fields, pos = {}, 0
    while pos < len(blob):
        (size,) = struct.unpack_from('<I', blob, pos)
        field = blob[pos + 4:pos + 4 + size]
        if len(field) != size or b'=' not in field:
            raise ValueError('bad header field')
        name, value = field.split(b'=', 1)
        fields[name.decode()] = value
        pos += 4 + size
    return fields


def _ros1_records(blob: bytes) -> list[tuple[dict[str, bytes], bytes]]:
    records, pos = [], 0
    while pos < len(blob):
        (header_size,) = struct.unpack_from('<I', blob, pos)
        header = blob[pos + 4:pos + 4 + header_size]
        (data_size,) = struct.unpack_from('<I', blob, pos + 4 + header_size)
        data = blob[pos + 8 + header_size:pos + 8 + header_size + data_size]
        if len(header) != header_size or len(data) != data_size:
            raise ValueError('record cut off')
        records.append((_ros1_header(header), data))
        pos += 8 + header_size + data_size
    return records


def ros1_messages(path: pathlib.Path, topic: str) -> list[tuple[int, bytes]]:
    """Messages of ``topic`` in a ROS 1 bag, by walking its records (chunks included)."""
    blob = path.read_bytes()
    if not blob.startswith(ROS1_MAGIC):
        raise ValueError('not a ROS 1 bag')
    connections: dict[int, str] = {}
    found = []

    def walk(records: list[tuple[dict[str, bytes], bytes]], nested: bool) -> None:
        for header, data in records:
            op = header['op']
            if op == b'\x07':
                (conn,) = struct.unpack('<I', header['conn'])
                connections[conn] = header['topic'].decode()
            elif op == b'\x02':
                (conn,) = struct.unpack('<I', header['conn'])
                sec, nsec = struct.unpack('<II', header['time'])
                if connections.get(conn) == topic:
                    found.append((sec * 1_000_000_000 + nsec, data))
            elif op == b'\x05':
                if nested:
                    raise ValueError('chunk in a chunk')
                compression = header['compression']
                if compression == b'none':
                    inner = data
                elif compression == b'bz2':
                    inner = bz2.decompress(data)
                elif compression == b'lz4':
                    from lz4.frame import decompress
                    inner = decompress(data)
                else:
                    raise ValueError('unknown compression')
                (size,) = struct.unpack('<I', header['size'])
                if len(inner) != size:
                    raise ValueError('chunk size mismatch')
                walk(_ros1_records(inner), True)

    walk(_ros1_records(blob[len(ROS1_MAGIC):]), False)
    return found


def ros1_record_spans(blob: bytes) -> list[tuple[int, int]]:
    """``(start, length)`` of the top-level records of a ROS 1 bag (for targeted mutations)."""
    spans, pos = [], len(ROS1_MAGIC)
    while pos + 4 <= len(blob):
        (header_size,) = struct.unpack_from('<I', blob, pos)
        if pos + 8 + header_size > len(blob):
            break
        (data_size,) = struct.unpack_from('<I', blob, pos + 4 + header_size)
        length = 8 + header_size + data_size
        spans.append((pos, length))
        pos += length
    return spans


def mcap_record_spans(blob: bytes) -> list[tuple[int, int]]:
    """``(start, length)`` of the top-level records of an MCAP file (for targeted mutations)."""
    spans, pos = [], 8
    while pos + 9 <= len(blob) - 8:
        _, length = struct.unpack_from('<BQ', blob, pos)
        spans.append((pos, 9 + length))
        pos += 9 + length
    return spans
