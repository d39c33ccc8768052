"""Atomic, versioned, checksummed files: chains, checkpoints and agent files.

A container file is::

    MAGIC (8 bytes) | header length (8 bytes, little endian) | JSON header | payload

The JSON header names the ``kind`` of file, its ``format_version``, the
payload's length and SHA-256.  Reading checks all four, so a truncated,
corrupted or foreign file is refused with :class:`ChainFormatError` before
anything is built from it.  Writing goes to a temporary file in the same
folder, is flushed to disk and then renamed over the target, so a crash
leaves either the old file or the new one, never half of one.

Payloads are data only: a chain is an ``.npz``; checkpoints and agent files
(:func:`save_state`) an ``.npz`` of a JSON document and arrays
(:mod:`ibrl.core.state_io`).  Every ``.npz`` is read with
``allow_pickle=False``, so loading a file never runs code from it.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ibrl.core import state_io
from ibrl.core.chain import InstanceChain
from ibrl.core.errors import ChainFormatError

MAGIC = b"IBRLFIL1"
CHAIN_FORMAT_VERSION = 1


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file + fsync + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp makes the file 0600; give it the mode a plain open() would (0666 less the umask)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError) and exc.errno is not None and exc.filename is None:
            # e.g. ENOSPC from write/fsync says nothing about which file: name the target
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
        raise


def atomic_write_text(path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def write_container(path, kind: str, format_version: int, payload: bytes, meta: dict | None = None) -> None:
    """Write ``payload`` with a header naming ``kind`` and ``format_version``, atomically."""
    header = {
        "kind": kind,
        "format_version": int(format_version),
        "payload_bytes": len(payload),
        "sha256": hashlib.sha256(payload).hexdigest(),
        "meta": meta or {},
    }
    head = json.dumps(header, sort_keys=True).encode("utf-8")
    atomic_write_bytes(path, MAGIC + len(head).to_bytes(8, "little") + head + payload)


def read_container(path, kind: str, format_version: int, older: dict[int, str] | None = None) -> tuple[dict, bytes]:
    """Read a container written by :func:`write_container`; returns ``(header, payload)``.

    Raises ChainFormatError naming the file if it is not such a file, is of
    another kind or version, is truncated, or fails its checksum.  ``older``
    maps a retired format version to the message its files are refused with.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ChainFormatError(f"{path}: no such file") from None
    if raw[:8] != MAGIC:
        raise ChainFormatError(f"{path}: not an ibrl file (bad magic {raw[:8]!r}); expected a file written by ibrl")
    if len(raw) < 16:
        raise ChainFormatError(f"{path}: truncated (no header)")
    head_len = int.from_bytes(raw[8:16], "little")
    if len(raw) < 16 + head_len:
        raise ChainFormatError(f"{path}: truncated inside the header")
    try:
        header = json.loads(raw[16 : 16 + head_len].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ChainFormatError(f"{path}: corrupted header: {exc}") from None
    if header.get("kind") != kind:
        raise ChainFormatError(f"{path}: holds a {header.get('kind')!r}, expected a {kind!r}")
    if older and header.get("format_version") in older:
        raise ChainFormatError(older[header["format_version"]])
    if header.get("format_version") != format_version:
        raise ChainFormatError(
            f"{path}: {kind} format version {header.get('format_version')} is not supported "
            f"(this ibrl reads version {format_version})"
        )
    payload = raw[16 + head_len :]
    if len(payload) != header.get("payload_bytes"):
        raise ChainFormatError(
            f"{path}: truncated: payload has {len(payload)} bytes, header says {header.get('payload_bytes')}"
        )
    if hashlib.sha256(payload).hexdigest() != header.get("sha256"):
        raise ChainFormatError(f"{path}: checksum mismatch: the file is corrupted")
    return header, payload


def save_chain(chain: InstanceChain, path) -> None:
    """Save an :class:`~ibrl.core.chain.InstanceChain` (held instances only) to ``path``, atomically.

    The payload is an ``.npz`` of the array fields of ``chain.to_state()``;
    its scalar fields go into the header's ``meta``.
    """
    state = chain.to_state()
    arrays = {k: v for k, v in state.items() if isinstance(v, np.ndarray)}
    meta = {k: v for k, v in state.items() if not isinstance(v, np.ndarray)}
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    write_container(path, "instance-chain", CHAIN_FORMAT_VERSION, buf.getvalue(), meta)


def load_chain(path) -> InstanceChain:
    """Load a chain saved by :func:`save_chain`; time ids are preserved.

    Raises ChainFormatError naming the file if it is truncated, corrupted,
    of another kind or version, or holds a state ``InstanceChain.from_state``
    refuses (the message names the field).
    """
    header, payload = read_container(path, "instance-chain", CHAIN_FORMAT_VERSION)
    try:
        with np.load(io.BytesIO(payload), allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
    except Exception as exc:  # checksum passed, so this is a writer bug or a forged file
        raise ChainFormatError(f"{path}: payload is not a valid chain archive: {exc}") from None
    meta = header.get("meta")
    if not isinstance(meta, dict):
        raise ChainFormatError(f"{path}: the header has no chain settings (meta)")
    try:
        return InstanceChain.from_state({**meta, **arrays})
    except ChainFormatError as exc:
        raise ChainFormatError(f"{path}: {exc}") from None


#: Version 2: a state tree as JSON + ``.npz`` (:mod:`ibrl.core.state_io`).  Version 1 was a pickle, never loaded.
CHECKPOINT_FORMAT_VERSION = 2
#: the ``.npz`` member holding the JSON document of a state file
DOCUMENT = "__document__"


def _older_version_message(path, kind: str) -> str:
    return (f"{path}: this {kind} was written by an older ibrl (format version 1, a pickle) and cannot be loaded "
            "safely; this ibrl reads version 2 (JSON + arrays) only")


def save_state(path, tree: Any, kind: str = "checkpoint", meta: dict | None = None, root: str = "state") -> None:
    """Write the state tree ``tree`` (see :mod:`ibrl.core.state_io`) into a checksummed container, atomically.

    The payload is an ``.npz``: the tree's JSON document (member
    ``__document__``, UTF-8 bytes) and its arrays.  Raises
    :class:`~ibrl.core.state_io.StateError` naming the path (under ``root``)
    of a value a state file cannot hold; nothing is written then.
    """
    document, arrays = state_io.encode(tree, root)
    text = json.dumps(document, allow_nan=False, separators=(",", ":")).encode("utf-8")
    buf = io.BytesIO()
    np.savez(buf, **{DOCUMENT: np.frombuffer(text, dtype=np.uint8)}, **arrays)
    write_container(path, kind, CHECKPOINT_FORMAT_VERSION, buf.getvalue(), meta)


def load_state(path, kind: str = "checkpoint") -> tuple[Any, dict]:
    """Read a state tree written by :func:`save_state`; returns ``(tree, meta)``.

    Safe on any file: the JSON parser and ``np.load(allow_pickle=False)``
    only make data, and only allow-listed classes are built.

    Raises
    ------
    ChainFormatError
        Naming the file, if it is missing, truncated, corrupted, of another
        kind, written by an older ibrl (a pickle: refused unread), malformed,
        or names a class a state file may not hold.
    """
    header, payload = read_container(path, kind, CHECKPOINT_FORMAT_VERSION,
                                     older={1: _older_version_message(path, kind)})
    try:
        with np.load(io.BytesIO(payload), allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
    except Exception as exc:  # checksum passed, so this is a writer bug or a forged file
        raise ChainFormatError(f"{path}: payload is not a valid state archive: {exc}") from None
    raw = arrays.pop(DOCUMENT, None)
    if raw is None or raw.dtype != np.uint8 or raw.ndim != 1:
        raise ChainFormatError(f"{path}: the state archive has no document")
    try:
        document = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ChainFormatError(f"{path}: corrupted state document: {exc}") from None
    return state_io.decode(document, arrays, where=str(path)), header["meta"]
