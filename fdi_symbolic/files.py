"""Safe file input and output shared by every layer: bounded reads of regular files, atomic writes.

Reading user files goes through :func:`read_text`: it accepts regular files only (no folder, FIFO, device such as
``/dev/zero``), refuses files above a stated size before reading them, and decodes UTF-8 strictly.  Writing goes
through :func:`write_files`: every file is first written to a hidden temporary file beside its target and then
renamed over it, so a failure (disk full, permission, Ctrl-C) leaves the previous files intact and no temporary
file behind.  Only the named files are touched; everything else in the folder is left alone.

Examples
--------
>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> [p.name for p in write_files(d, {"a.txt": "hello"})]
['a.txt']
>>> read_text(d / "a.txt", "note", 100)
'hello'
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import BinaryIO

from .errors import FDIError

__all__ = ["read_text", "open_binary", "write_files", "writable_dir", "MAX_MODEL_FILE_BYTES", "MAX_RECORD_FILE_BYTES",
           "MAX_RECORD_ARRAY_BYTES"]

MAX_MODEL_FILE_BYTES = 1 << 20          # 1 MiB: a model file is a few kB
MAX_RECORD_FILE_BYTES = 1 << 30         # 1 GiB: about 10 million samples of a 6-column CSV record
#: memory of the arrays a record CSV is read into (float64 per numeric column and row, a label pointer per row):
#: checked from the file's line count before the values are read; the reader peaks at a small multiple of it
MAX_RECORD_ARRAY_BYTES = 1 << 30


def _mib(n: int) -> str:
    return f"{n / (1 << 20):g} MiB"


def read_text(path: str | os.PathLike, what: str, limit: int, error: type[Exception] = FDIError) -> str:
    """Text of the regular file *path* (UTF-8), refusing other kinds of files and files over *limit* bytes.

    Raises *error* (an :class:`~fdi_symbolic.errors.FDIError` subclass) naming the file and what was expected.

    Examples
    --------
    >>> try:
    ...     read_text("/dev/zero", "model file", 1000)
    ... except FDIError as exc:
    ...     print(exc)
    model file '/dev/zero' is not a regular file (a character device): expected a text file
    """
    try:
        p = Path(path)
    except TypeError:
        raise error(f"{what}: expected a file path, got {type(path).__name__}") from None
    name = str(p)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise error(f"{what} {name!r} not found") from None
    except OSError as exc:
        raise error(f"{what} {name!r} cannot be read: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{what} {name!r} is not a regular file ({_kind(st.st_mode)}): expected a text file")
    if st.st_size > limit:
        raise error(f"{what} {name!r} is {_mib(st.st_size)}: the limit is {_mib(limit)}")
    try:
        # O_NONBLOCK: if the path was swapped for a FIFO since the stat, opening it must not block
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise error(f"{what} {name!r} cannot be read: {exc.strerror or exc}") from None
    with os.fdopen(fd, "rb") as fh:
        if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
            raise error(f"{what} {name!r} is not a regular file: expected a text file")
        data = fh.read(limit + 1)
    if len(data) > limit:
        raise error(f"{what} {name!r} is larger than the limit of {_mib(limit)}")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what} {name!r} is not UTF-8 text (byte {exc.start}: {data[exc.start:exc.start + 1]!r})") from None


def open_binary(path: str | os.PathLike, what: str, limit: int, error: type[Exception] = FDIError) -> BinaryIO:
    """The regular file *path* opened for binary reading, after the checks of :func:`read_text` (a regular file of at
    most *limit* bytes); for readers that stream a large file instead of holding its text.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "a.csv"
    >>> _ = p.write_text("t\\n0\\n")
    >>> with open_binary(p, "record file", 100) as fh:
    ...     fh.read()
    b't\\n0\\n'
    """
    try:
        p = Path(path)
    except TypeError:
        raise error(f"{what}: expected a file path, got {type(path).__name__}") from None
    name = str(p)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise error(f"{what} {name!r} not found") from None
    except OSError as exc:
        raise error(f"{what} {name!r} cannot be read: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{what} {name!r} is not a regular file ({_kind(st.st_mode)}): expected a text file")
    if st.st_size > limit:
        raise error(f"{what} {name!r} is {_mib(st.st_size)}: the limit is {_mib(limit)}")
    try:
        # O_NONBLOCK: if the path was swapped for a FIFO since the stat, opening it must not block
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise error(f"{what} {name!r} cannot be read: {exc.strerror or exc}") from None
    fh = os.fdopen(fd, "rb")
    if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
        fh.close()
        raise error(f"{what} {name!r} is not a regular file: expected a text file")
    return fh


def _kind(mode: int) -> str:
    for test, label in ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                        (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return label
    return "not a plain file"


def writable_dir(path: str | os.PathLike, what: str, error: type[Exception] = FDIError) -> Path:
    """Create the folder *path* if needed and check that files can be written in it; return it.

    Call it before long computations whose results go there, so that a bad ``--out`` fails at once.

    Examples
    --------
    >>> import tempfile
    >>> writable_dir(tempfile.mkdtemp(), "output folder").is_dir()
    True
    """
    p = Path(path)
    try:
        if p.exists() and not p.is_dir():
            raise error(f"{what} {str(p)!r} exists and is not a folder")
        p.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".fdi-write-test-", dir=p)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise error(f"{what} {str(p)!r} is not writable: {exc.strerror or exc}") from None
    return p


def write_files(folder: str | os.PathLike, files: Mapping[str, str], error: type[Exception] = FDIError) -> list[Path]:
    """Write ``{file name: text}`` into *folder*, each file atomically; leave every other file alone.

    All texts are written to hidden temporary files in *folder* first; only when every one is complete are they
    renamed over their targets.  On any failure, Ctrl-C included, the temporary files are removed, the previous
    files stay as they were and *error* is raised (KeyboardInterrupt is re-raised as it is).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> (d / "mine.txt").write_text("keep")
    4
    >>> _ = write_files(d, {"gen.txt": "new"})
    >>> sorted(p.name for p in d.iterdir())
    ['gen.txt', 'mine.txt']
    """
    out = writable_dir(folder, "output folder", error)
    for fname in files:
        if not isinstance(fname, str) or not fname or "/" in fname or os.sep in fname or fname in (".", ".."):
            raise error(f"file name {fname!r} is not a plain file name")
        target = out / fname
        if target.is_dir() and not target.is_symlink():
            raise error(f"{str(target)!r} is a folder: cannot replace it with a generated file")
    umask = os.umask(0)
    os.umask(umask)
    temps: list[tuple[str, Path]] = []
    renamed = 0
    try:
        for fname, text in files.items():
            fd, tmp = tempfile.mkstemp(prefix=f".{fname}.", suffix=".tmp", dir=out)
            temps.append((fname, Path(tmp)))
            with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp, 0o666 & ~umask)
        for fname, tmp in temps:
            os.replace(tmp, out / fname)
            renamed += 1
    except BaseException as exc:
        for _, tmp in temps:
            try:
                tmp.unlink()
            except FileNotFoundError:
                pass
        if isinstance(exc, OSError):
            kept = "the previous files are unchanged" if not renamed else f"{renamed} of {len(temps)} files were replaced"
            raise error(f"cannot write {str(out)!r}: {exc.strerror or exc}; {kept}") from None
        raise
    return [out / f for f in files]
