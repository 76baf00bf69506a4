"""Optional HMAC-SHA256 signatures of model files (stdlib ``hmac``).

The model file's sha256 detects corruption and edits, not forgery: whoever can write the file
can recompute it. A site that wants the generator to run only models it trained gives the
trainer a key file (``signing_key_file``) and the generator the same file
(``require_signature_key_file``): the trainer stores ``HMAC-SHA256(key, sha256)`` in the file,
and the generator refuses any model without a valid signature by that key. It protects against
a model written by someone who can write model files but cannot read the key; it does not hide
the model, and it is only as safe as the key file's permissions.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import pathlib

ALGORITHM = 'HMAC-SHA256'
MIN_KEY_BYTES = 16


class SigningKeyError(ValueError):
    """A key file cannot be used (the message names the file)."""


def load_key(path: str | os.PathLike[str]) -> bytes:
    """Read a key file: its bytes, surrounding whitespace removed; at least 16 bytes.

    Raises
    ------
    SigningKeyError
        The file cannot be read or is too short.
    """
    source = pathlib.Path(path)
    try:
        key = source.read_bytes().strip()
    except OSError as error:
        raise SigningKeyError(f'{source}: cannot read the signing key file: '
                              f'{error.strerror or error}') from None
    if len(key) < MIN_KEY_BYTES:
        raise SigningKeyError(f'{source}: a signing key needs at least {MIN_KEY_BYTES} bytes, '
                              f'the file has {len(key)} (e.g. head -c 32 /dev/urandom | base64)')
    return key


def key_id(key: bytes) -> str:
    """Short public name of a key (the first 16 hex digits of its sha256)."""
    return hashlib.sha256(key).hexdigest()[:16]


def signature(checksum: str, key: bytes) -> dict[str, str]:
    """Return the ``signature`` object of a model file whose content has this sha256."""
    mac = hmac.new(key, checksum.encode('ascii'), hashlib.sha256).hexdigest()
    return {'algorithm': ALGORITHM, 'key_id': key_id(key), 'mac': mac}


def verify(stored: object, checksum: str, key: bytes) -> str:
    """Return what is wrong with a model file's signature for ``key`` ('' when it is valid)."""
    if stored is None:
        return 'it is not signed'
    if not isinstance(stored, dict) or stored.get('algorithm') != ALGORITHM:
        return 'its signature is not an HMAC-SHA256 signature'
    if stored.get('key_id') != key_id(key):
        return f'it is signed with another key ({stored.get("key_id")!r}, expected {key_id(key)!r})'
    expected = signature(checksum, key)['mac']
    mac = stored.get('mac')
    if not isinstance(mac, str) or not hmac.compare_digest(mac, expected):
        return 'its signature does not match its content (forged or edited)'
    return ''


__all__ = ['ALGORITHM', 'SigningKeyError', 'key_id', 'load_key', 'signature', 'verify']
