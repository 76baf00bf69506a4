"""Bounds of a JSON text checked before it is parsed, in chunks: memory of a few chunks.

:func:`check_json_bounds` measures, outside strings, the nesting depth of ``[``/``{``, the
length of every number literal and the count of items (values and keys, counted by their
separators: commas, colons and opening brackets), and raises :class:`JsonBoundsError` when one
exceeds its limit. It reads the text one chunk at a time (:data:`CHUNK_BYTES`) with C-level
``re`` and ``bytes`` operations and a numpy cumulative sum over the brackets of a chunk only,
so its extra memory is a few chunks whatever the size of the text, and no Python code runs per
byte or per token. Strings are skipped with their escapes, also across chunk boundaries.

On valid JSON the figures are exact: a number literal is a maximal run of ``-+0-9.eE`` outside
strings (the one such run in ``true``/``false`` is an ``e`` of length 1). On invalid JSON they
are exact up to the first invalid byte, where a parser stops anyway.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

CHUNK_BYTES = 1 << 20
"""Bytes scanned at a time (the scan holds about three chunk-sized copies)."""

_NUMBER_CHARACTERS = b'-+0123456789.eE'
_INTEGER_CHARACTERS = b'-0123456789'
_NUMBER_MASK = bytes(ord('n') if byte in _NUMBER_CHARACTERS else ord(' ')
                     for byte in range(256))
# A string from its opening quote: to its closing quote, or to the end of the chunk.
_STRING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*(?:"|\Z)', re.DOTALL)
# The rest of a string the previous chunk ended in, up to (not including) its closing quote.
_STRING_REST = re.compile(rb'[^"\\]*(?:\\.[^"\\]*)*', re.DOTALL)
# Appended to a chunk: its quote closes a string the chunk ends in, or opens one (then it runs
# to the end); the two cases leave different tails (see _JsonScan._outside_strings).
_SENTINEL = b'\x01"\x01'
_OPEN_TAIL = b'\x01"'
_NOT_BRACKETS = bytes(sorted(set(range(256)) - set(b'[]{}')))
_DEPTH_STEP = np.zeros(256, dtype=np.int8)
_DEPTH_STEP[list(b'[{')] = 1
_DEPTH_STEP[list(b']}')] = -1


class JsonBoundsError(ValueError):
    """A JSON text nests too deep, has too long a number or too many items (the message says)."""


@dataclass(frozen=True)
class JsonBounds:
    """What :func:`check_json_bounds` measured."""

    depth: int
    """Deepest nesting of ``[`` / ``{`` (0: a bare scalar)."""
    items: int
    """Commas, colons and opening brackets outside strings: at least the number of values and
    keys less one, at most that plus the number of arrays and objects."""


def check_json_bounds(data: bytes, *, max_depth: int, max_number_chars: int,
                      max_items: int) -> JsonBounds:
    """Measure a JSON text in chunks; raise if it exceeds a bound.

    Parameters
    ----------
    data : bytes
        The JSON text (UTF-8: every byte that matters is ASCII).
    max_depth, max_number_chars, max_items : int
        The limits.

    Returns
    -------
    JsonBounds

    Raises
    ------
    JsonBoundsError
        Saying which bound and by how much: ``an integer of N digits`` or ``a number of N
        characters`` (the first number over the limit), ``JSON nested N deep`` (the deepest
        point), ``N items`` (commas, colons and opening brackets outside strings).
    """
    scan = _JsonScan(max_number_chars)
    view = memoryview(data)
    for start in range(0, len(data), CHUNK_BYTES):
        scan.feed(bytes(view[start:start + CHUNK_BYTES]))
    scan.end_number()
    if scan.deepest > max_depth:
        raise JsonBoundsError(f'JSON nested {scan.deepest} deep (limit {max_depth})')
    if scan.items > max_items:
        raise JsonBoundsError(f'{scan.items} JSON items (values and keys: commas, colons and '
                              f'opening brackets; limit {max_items})')
    return JsonBounds(depth=scan.deepest, items=scan.items)


class _JsonScan:
    """The state carried from chunk to chunk."""

    def __init__(self, max_number_chars: int) -> None:
        self.max_number_chars = max_number_chars
        self._long_run = b'n' * (max_number_chars + 1)
        self.in_string = False
        self.escaped = False  # the next chunk's first byte is escaped (a string's backslash)
        self.depth = 0
        self.deepest = 0
        self.items = 0
        self.number = 0  # characters so far of the number literal the last chunk ended in
        self.number_is_integer = True

    def feed(self, chunk: bytes) -> None:
        """Scan the next chunk (non-empty)."""
        start = self._skip_string_rest(chunk) if self.in_string else 0
        if start < len(chunk):
            self._count(self._outside_strings(chunk[start:]))

    def _skip_string_rest(self, chunk: bytes) -> int:
        """Skip the rest of the string the last chunk ended in; return where it ends."""
        start = 1 if self.escaped else 0
        self.escaped = False
        if start >= len(chunk):
            return len(chunk)
        end = _STRING_REST.match(chunk, start).end()  # type: ignore[union-attr]
        if end == len(chunk):
            return end
        if chunk[end] == ord('"'):
            self.in_string = False
            return end + 1
        self.escaped = True  # a lone backslash as the last byte
        return len(chunk)

    def _outside_strings(self, text: bytes) -> bytes:
        """Return ``text`` (which starts outside strings) with each string replaced by ``"``."""
        stripped = _STRING.sub(b'"', text + _SENTINEL)
        if stripped.endswith(_OPEN_TAIL):
            return stripped[:-len(_OPEN_TAIL)]  # text ends outside strings
        # The sentinel's quote closed a string open at the end of text: the next chunk starts
        # inside it, escaped if text ends in an odd run of backslashes.
        self.in_string = True
        self.escaped = (len(text) - len(text.rstrip(b'\\'))) % 2 == 1
        return stripped[:-1]

    def _count(self, outside: bytes) -> None:
        """Add the items, brackets and number literals of text outside strings."""
        brackets = outside.translate(None, _NOT_BRACKETS)
        self.items += (outside.count(b',') + outside.count(b':') + brackets.count(b'[')
                       + brackets.count(b'{'))
        if brackets:
            levels = np.cumsum(_DEPTH_STEP[np.frombuffer(brackets, dtype=np.uint8)],
                               dtype=np.int64)
            self.deepest = max(self.deepest, self.depth + int(levels.max()))
            self.depth += int(levels[-1])
        self._numbers(outside)

    def _numbers(self, outside: bytes) -> None:
        """Check the number literals of text outside strings (the last one may go on)."""
        # One byte per byte, b'n' where a number character is: runs are found by bytes.find.
        mask = outside.translate(_NUMBER_MASK)
        lead = mask.find(b' ')
        if lead < 0:
            self._extend_number(outside)
            return
        self._extend_number(outside[:lead])
        self.end_number()
        start = mask.find(self._long_run, lead)
        if start >= 0:
            end = mask.find(b' ', start)
            if end >= 0:
                self._extend_number(outside[start:end])
                self.end_number()
        tail = len(outside) - 1 - mask.rfind(b' ')
        self._extend_number(outside[len(outside) - tail:])

    def _extend_number(self, part: bytes) -> None:
        self.number += len(part)
        if self.number_is_integer and part.translate(None, _INTEGER_CHARACTERS):
            self.number_is_integer = False

    def end_number(self) -> None:
        """End the number literal being read (if any): check its length."""
        length, integer = self.number, self.number_is_integer
        self.number, self.number_is_integer = 0, True
        if length > self.max_number_chars:
            found = (f'an integer of {length} digits' if integer
                     else f'a number of {length} characters')
            raise JsonBoundsError(f'{found} (limit {self.max_number_chars} characters)')
