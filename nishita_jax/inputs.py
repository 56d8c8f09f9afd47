"""The files a command reads (a scene, its IES and mesh files): regular, bounded, decoded once.

Every input file is checked before it is read: it must be a regular file
(not a folder, a device such as ``/dev/zero``, a pipe that would block
forever) and at most `MAX_INPUT_BYTES` long, and it is read with that cap,
so that a file that grows while it is read cannot make the read endless.
Text is decoded here too, with a message that says what the file is when it
is not the expected encoding (a UTF-16 file saved by a Windows editor, a
binary file), instead of a parser's complaint about line 1, column 1.

`read_bytes` raises what the caller's `err` makes of the message (a
`SceneError` naming the key that names the file, an `IESError`), so the
message names both the file and where the scene refers to it.
"""

from __future__ import annotations

import os
import stat
from typing import Callable

from .errors import InputError

__all__ = ["MAX_INPUT_BYTES", "read_bytes", "decode_text", "check_regular"]

#: the largest input file read (a scene, an IES file, a mesh); the biggest
#: meaningful ones are meshes of a few million triangles, well below this
MAX_INPUT_BYTES = 256 << 20

ErrorOf = Callable[[str], InputError]

_BOMS = (
    (b"\xff\xfe\x00\x00", "UTF-32"),
    (b"\x00\x00\xfe\xff", "UTF-32"),
    (b"\xff\xfe", "UTF-16"),
    (b"\xfe\xff", "UTF-16"),
)


def check_regular(path: str, err: ErrorOf, what: str = "file") -> int:
    """The size of `path` in bytes, or `err` if it is missing, not a regular file or too large."""
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise err(f"no such {what}: {path}") from None
    except OSError as exc:
        raise err(f"{path}: cannot read: {exc.strerror}") from None
    if stat.S_ISDIR(info.st_mode):
        raise err(f"{path}: is a folder, not a file")
    if not stat.S_ISREG(info.st_mode):
        raise err(f"{path}: is not a regular file (a device, a pipe or a socket)")
    if info.st_size > MAX_INPUT_BYTES:
        raise err(f"{path}: {info.st_size / 2**20:.0f} MiB is larger than an input file may be ({MAX_INPUT_BYTES >> 20} MiB)")
    return info.st_size


def read_bytes(path: str | os.PathLike, err: ErrorOf, what: str = "file") -> bytes:
    """The bytes of a regular input file, read with the `MAX_INPUT_BYTES` cap."""
    path = os.fspath(path)
    check_regular(path, err, what)
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_INPUT_BYTES + 1)
    except OSError as exc:
        raise err(f"{path}: cannot read: {exc.strerror}") from None
    if len(raw) > MAX_INPUT_BYTES:
        raise err(f"{path}: grew beyond {MAX_INPUT_BYTES >> 20} MiB while it was read")
    return raw


def decode_text(raw: bytes, path: str, err: ErrorOf, *, encoding: str = "utf-8") -> str:
    """`raw` decoded as `encoding` (a UTF-8 byte-order mark is dropped); other encodings refused by name."""
    for bom, name in _BOMS:
        if raw.startswith(bom):
            raise err(f"{path}: is {name} text (it starts with a {name} byte-order mark); save it as UTF-8")
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    if b"\0" in raw[:4096]:
        raise err(f"{path}: is a binary file (it holds NUL bytes), not text")
    try:
        return raw.decode(encoding)
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise err(f"{path}: line {line}: byte 0x{raw[exc.start]:02x} is not {encoding.upper()} text; save the file as UTF-8") from None
