"""Which UDP addresses a process has bound: read from /proc, no external tools needed."""

from __future__ import annotations

import ipaddress
import os
import pathlib


def _socket_inodes(pid: int | str) -> set[str]:
    inodes = set()
    for fd in pathlib.Path(f'/proc/{pid}/fd').iterdir():
        try:
            target = os.readlink(fd)
        except OSError:  # the fd closed while we looked
            continue
        if target.startswith('socket:['):
            inodes.add(target[len('socket:['):-1])
    return inodes


def _decode_ipv4(hex_address: str) -> str:
    # /proc/net/udp prints the address in host (little-endian) byte order.
    return str(ipaddress.IPv4Address(bytes.fromhex(hex_address)[::-1]))


def _decode_ipv6(hex_address: str) -> str:
    raw = bytes.fromhex(hex_address)
    # four 32-bit words, each in host byte order
    words = b''.join(raw[i:i + 4][::-1] for i in range(0, 16, 4))
    return str(ipaddress.IPv6Address(words))


def bound_udp_addresses(pid: int | str = 'self') -> list[tuple[str, int]]:
    """Return ``(address, port)`` of every UDP socket (IPv4 and IPv6) the process ``pid`` holds."""
    inodes = _socket_inodes(pid)
    found = []
    for table, decode in (('udp', _decode_ipv4), ('udp6', _decode_ipv6)):
        path = pathlib.Path(f'/proc/{pid}/net/{table}')
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] in inodes:
                address, port = fields[1].split(':')
                found.append((decode(address), int(port, 16)))
    return found
