"""The files a command writes: checked against its inputs before any work, written all together after it.

Before anything is computed (`Outputs.reserve`), every output path is
resolved (links followed) and refused with a `UsageError` naming its option
when

* it is one of the command's inputs: the scene file, its IES files, its mesh
  files (`Scene.inputs`), compared by resolved path and by inode;
* two outputs are the same file;
* an output folder (``export --radiance DIR``, the ``<stem>_meshes`` folder of
  ``--mitsuba``) holds an input, at any depth;
* it cannot be written: its folder does not exist or takes no new file
  there, or the target is a folder (for a file) or a special file (a device,
  a pipe, ``/proc``).  The test is the real one: the temporary file (or
  folder) that the output will be written to is created in the target's own
  folder there and then, and kept.

Then (`Outputs.commit`) every output is written to its temporary name, and
only when all of them are complete is each renamed into place (`os.replace`,
atomic for each file).  A failure or an interrupt before that leaves every
old file as it was and removes the temporaries; nothing is ever half written.
Images get a temporary name with their own extension, since OpenImageIO
picks the format by it.

Folders.  An export folder is written into a temporary folder: inside the
target folder when it exists, beside it when it does not.  A new folder is
then put in place by one rename, so it appears whole or not at all.  Into an
existing folder each file is renamed into place, after a check that no
destination is a folder or a special file; the folder may then hold the
files of both exports only if the process dies between two of those
renames (microseconds: no computation lies between them).  Files that the
export does not write are left alone.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import shutil
import stat
import tempfile
from typing import Callable, Iterator, Literal, Sequence

from .errors import InternalError, UsageError

__all__ = ["Outputs", "Output", "replace_atomically"]

#: prefix of every temporary name: hidden, and recognisably ours
TEMP_PREFIX = ".nishita-jax-tmp-"


@dataclasses.dataclass
class Output:
    """One output of a command.

    flag:    the option that named it (``--csv``), for the messages
    path:    the path as given
    kind:    "file": written to the temporary file `temp`, renamed to `path`;
             "folder": written into the temporary folder `temp`, which
             becomes the folder `path` (or whose entries move into it);
             "entries": written into the temporary folder `temp` made in
             `path`'s folder, whose entries (`entries`: name, is a folder)
             move into that folder (a Mitsuba scene and its meshes)
    suffix:  the temporary file's ending (an image's extension)
    temp:    the temporary file or folder, once reserved
    """

    flag: str
    path: str
    kind: Literal["file", "folder", "entries"]
    suffix: str = ""
    entries: tuple[tuple[str, bool], ...] = ()
    temp: str | None = None
    into_new: bool = False

    @property
    def real(self) -> str:
        return os.path.realpath(self.path)

    @property
    def parent(self) -> str:
        return os.path.dirname(os.path.abspath(self.path))

    @property
    def folder(self) -> str:
        """The folder the temporary is made in."""
        if self.kind == "folder" and not self.into_new:
            return self.real
        return self.parent

    def claims(self) -> list[tuple[str, bool]]:
        """(resolved path, is a folder) of everything this output writes or replaces."""
        if self.kind == "file":
            return [(self.real, False)]
        if self.kind == "folder":
            return [(self.real, True)]
        parent = os.path.realpath(self.parent)
        return [(os.path.join(parent, name), is_folder) for name, is_folder in self.entries]


def _identity(path: str) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino


def _inside(path: str, folder: str) -> bool:
    return os.path.commonpath([path, folder]) == folder


class Outputs:
    """The outputs of one command: `add` each, `reserve` before the work, `commit` after it.

    Use as a context manager around the work: leaving it by an exception
    removes whatever temporaries were made, and the old files stay.
    """

    def __init__(self, inputs: Sequence[str]) -> None:
        self.inputs = tuple(os.path.realpath(p) for p in inputs)
        self._input_ids = {i for i in (_identity(p) for p in inputs) if i is not None}
        self.items: list[Output] = []

    def add(self, flag: str, path: str | None, *, kind: Literal["file", "folder", "entries"] = "file", suffix: str = "",
            entries: Sequence[tuple[str, bool]] = ()) -> Output | None:
        """Register an output (None: the option was not given); see `Output`."""
        if path is None:
            return None
        out = Output(flag, os.fspath(path), kind, suffix, tuple(entries))
        self.items.append(out)
        return out

    # ------------------------------------------------------------------ checks

    def _refuse_inputs(self, out: Output) -> None:
        for claimed, is_folder in out.claims():
            if is_folder:
                held = [p for p in self.inputs if _inside(p, claimed)]
                if held:
                    raise UsageError(f"{out.flag} {out.path}: the folder {claimed} holds an input of the command ({held[0]}); "
                                     "write the export elsewhere")
            elif claimed in self.inputs or _identity(claimed) in self._input_ids:
                raise UsageError(f"{out.flag} {out.path}: is one of the command's inputs ({claimed}); refusing to write over it")

    def _refuse_kind(self, out: Output) -> None:
        if not os.path.isdir(out.parent):
            raise UsageError(f"{out.flag} {out.path}: the folder {out.parent} does not exist")
        for claimed, is_folder in out.claims():
            try:
                st = os.stat(claimed)
            except FileNotFoundError:
                out.into_new = out.into_new or (out.kind == "folder")
                continue
            except OSError as exc:
                raise UsageError(f"{out.flag} {out.path}: cannot be written: {exc.strerror or exc}") from None
            if is_folder and not stat.S_ISDIR(st.st_mode):
                raise UsageError(f"{out.flag} {out.path}: {claimed} exists and is not a folder")
            if not is_folder and stat.S_ISDIR(st.st_mode):
                raise UsageError(f"{out.flag} {out.path}: is a folder")
            if not is_folder and not stat.S_ISREG(st.st_mode):
                raise UsageError(f"{out.flag} {out.path}: is not a regular file (a device, a pipe or a socket); refusing to replace it")

    def _refuse_twice(self) -> None:
        seen: dict[str, Output] = {}
        for out in self.items:
            for claimed, _ in out.claims():
                other = seen.get(claimed)
                ident = _identity(claimed)
                if other is None and ident is not None:
                    other = next((o for c, o in seen.items() if _identity(c) == ident), None)
                if other is not None:
                    raise UsageError(f"{other.flag} and {out.flag} both write {claimed}; give each output its own file")
                seen[claimed] = out

    def reserve(self) -> None:
        """Every check of the module docstring; then the temporaries are made (the test of writability)."""
        for out in self.items:
            self._refuse_inputs(out)
            self._refuse_kind(out)
        self._refuse_twice()
        for out in self.items:
            try:
                if out.kind == "file":
                    fd, out.temp = tempfile.mkstemp(prefix=TEMP_PREFIX, suffix=out.suffix or "-" + os.path.basename(out.path),
                                                    dir=out.folder)
                    os.close(fd)
                else:
                    out.temp = tempfile.mkdtemp(prefix=TEMP_PREFIX, dir=out.folder)
            except OSError as exc:
                raise UsageError(f"{out.flag} {out.path}: cannot write in {out.folder}: {exc.strerror or exc}") from None

    # ------------------------------------------------------------------ writing

    def commit(self, writers: dict[str, Callable[[str], None]]) -> None:
        """Write each output by its writer (flag -> function of the temporary path), then move all into place."""
        for out in self.items:
            if out.temp is None:
                raise InternalError(f"{out.flag}: commit before reserve")
            writers[out.flag](out.temp)
        moves = [m for out in self.items for m in _moves(out)]
        targets = [dst for _, dst, _ in moves]
        if len(set(targets)) != len(targets):
            twice = next(t for t in targets if targets.count(t) > 1)
            raise UsageError(f"two outputs write the same file {twice}")
        for src, dst, is_dir in moves:
            _check_destination(src, dst, is_dir)
        for src, dst, _ in moves:
            os.replace(src, dst)
        self.discard()

    def discard(self) -> None:
        """Remove every temporary (what a failed or finished command leaves)."""
        for out in self.items:
            if out.temp is None:
                continue
            with contextlib.suppress(FileNotFoundError):
                if os.path.isdir(out.temp) and not os.path.islink(out.temp):
                    shutil.rmtree(out.temp)
                else:
                    os.unlink(out.temp)
            out.temp = None

    def __enter__(self) -> "Outputs":
        return self

    def __exit__(self, *exc: object) -> None:
        self.discard()


def _moves(out: Output) -> list[tuple[str, str, bool]]:
    """(source, destination, is a folder) renames that put `out` in place."""
    assert out.temp is not None
    if out.kind == "file":
        return [(out.temp, out.path, False)]
    if out.kind == "folder" and out.into_new and not os.path.exists(out.path):
        return [(out.temp, out.path, True)]
    return list(_merge(out.temp, out.real if out.kind == "folder" else os.path.realpath(out.parent)))


def _merge(src: str, dst: str) -> Iterator[tuple[str, str, bool]]:
    """Renames that move the entries of folder `src` into the existing folder `dst`, subfolders whole where new."""
    for name in sorted(os.listdir(src)):
        s, d = os.path.join(src, name), os.path.join(dst, name)
        if os.path.isdir(s) and os.path.isdir(d) and not os.path.islink(d):
            yield from _merge(s, d)
        else:
            yield s, d, os.path.isdir(s)


def _check_destination(src: str, dst: str, is_dir: bool) -> None:
    try:
        st = os.lstat(dst)
    except FileNotFoundError:
        return
    if is_dir:
        if not stat.S_ISDIR(st.st_mode) or os.listdir(dst):
            raise UsageError(f"{dst}: exists and is not an empty folder; refusing to replace it")
    elif not stat.S_ISREG(st.st_mode) and not stat.S_ISLNK(st.st_mode):
        raise UsageError(f"{dst}: is a folder or a special file; refusing to replace it with {os.path.basename(src)}")


@contextlib.contextmanager
def replace_atomically(path: str, *, suffix: str = "") -> Iterator[str]:
    """A temporary path in `path`'s folder; renamed to `path` when the block ends without an exception.

    For one file written from Python (`pictures.write_image`): a failure
    leaves the old file as it was and no temporary behind.
    """
    folder = os.path.dirname(os.path.abspath(path))
    try:
        fd, tmp = tempfile.mkstemp(prefix=TEMP_PREFIX, suffix=suffix or "-" + os.path.basename(path), dir=folder)
    except OSError as exc:
        raise OSError(f"cannot write {path!r}: {exc.strerror or exc}") from None
    os.close(fd)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
