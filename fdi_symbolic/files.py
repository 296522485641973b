"""Safe file input and output shared by every layer: bounded reads of regular files, atomic writes.

Reading user files goes through :func:`read_text`: it accepts regular files only (no folder, FIFO, device such as
``/dev/zero``), refuses files above a stated size before reading them, and decodes UTF-8 strictly.  Every file the
project writes (generated code, tables, figures, records, benchmark results) goes through :func:`write_files` (or
:func:`write_file`, :func:`save_figure`, :func:`write_file_sets`): each file is first written to a hidden
temporary file beside its target and synced, then renamed over it once the whole set is complete, the previous
versions kept until all are in place, so a failure (disk full, permission, Ctrl-C) leaves the previous set intact,
never a mix, and no temporary file behind.  A symbolic link at a target name is replaced by the new regular file,
never written through; the folder the caller names may itself be a link (it is followed, as any path the user
gives).  Only the named files are touched; everything else in the folder is left alone.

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

import io
import os
import secrets
import stat
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, BinaryIO, TextIO

from .errors import FDIError

__all__ = ["read_text", "open_binary", "write_files", "write_file", "write_file_sets", "save_figure", "writable_dir",
           "FileData", "MAX_MODEL_FILE_BYTES", "MAX_RECORD_FILE_BYTES", "MAX_RECORD_ARRAY_BYTES"]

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

    Parameters
    ----------
    path : str or os.PathLike
        The file to read.
    what : str
        What the file is, for messages (``"model file"``).
    limit : int
        The largest size accepted, in bytes.
    error : type of Exception
        The exception class raised on a refusal (default :class:`~fdi_symbolic.errors.FDIError`).

    Returns
    -------
    str
        The file's text.

    Examples
    --------
    >>> try:
    ...     read_text("/dev/zero", "model file", 1000)
    ... except FDIError as exc:
    ...     print(exc)
    model file '/dev/zero' is not a regular file (a character device): expected a text file
    """
    with open_binary(path, what, limit, error) as fh:
        data = fh.read(limit + 1)
    name = str(path)
    if len(data) > limit:
        raise error(f"{what} {name!r} is larger than the limit of {_mib(limit)}")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what} {name!r} is not UTF-8 text (byte {exc.start}: {data[exc.start:exc.start + 1]!r})") from None


def open_binary(path: str | os.PathLike, what: str, limit: int, error: type[Exception] = FDIError) -> BinaryIO:
    """The regular file *path* opened for binary reading, after the checks of :func:`read_text` (a regular file of at
    most *limit* bytes); for readers that stream a large file instead of holding its text.

    Parameters
    ----------
    path : str or os.PathLike
        The file to open.
    what : str
        What the file is, for messages (``"record file"``).
    limit : int
        The largest size accepted, in bytes.
    error : type of Exception
        The exception class raised on a refusal (default :class:`~fdi_symbolic.errors.FDIError`).

    Returns
    -------
    binary file object
        Open for reading; the caller closes it.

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


def writable_dir(path: str | os.PathLike, what: str, error: type[Exception] = FDIError, link: bool = True) -> Path:
    """Create the folder *path* if needed and check that files can be written in it; return it.

    Call it before long computations whose results go there, so that a bad ``--out`` fails at once.  A folder the
    user named may be a symbolic link to a folder (it is followed, as any path the user gives); with
    ``link=False`` (a folder the project names itself, such as ``codegen-all``'s ``OUT/<name>``) a link is refused.

    Parameters
    ----------
    path : str or os.PathLike
        The folder (created, with its parents, when missing).
    what : str
        What the folder is, for messages (``"output folder"``).
    error : type of Exception
        The exception class raised when it cannot be used (default :class:`~fdi_symbolic.errors.FDIError`).
    link : bool
        Whether *path* may be a symbolic link to a folder (default True: followed); False refuses a link.

    Returns
    -------
    pathlib.Path
        The folder.

    Examples
    --------
    >>> import tempfile
    >>> writable_dir(tempfile.mkdtemp(), "output folder").is_dir()
    True
    """
    try:
        p = Path(path)
    except TypeError:
        raise error(f"{what}: expected a folder path, got {type(path).__name__}") from None
    try:
        if not link and p.is_symlink():
            raise error(f"{what} {str(p)!r} is a symbolic link: the project writes only into real folders it names "
                        "itself (remove the link, or name its destination)")
        if p.exists() and not p.is_dir():
            raise error(f"{what} {str(p)!r} exists and is not a folder")
        p.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".fdi-write-test-", dir=p)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise error(f"{what} {str(p)!r} is not writable: {exc.strerror or exc}") from None
    return p


#: what a file may hold: text (UTF-8), bytes, or a function that writes text into an open file (streamed)
FileData = str | bytes | Callable[[TextIO], Any]


def write_files(folder: str | os.PathLike, files: Mapping[str, FileData],
                error: type[Exception] = FDIError) -> list[Path]:
    """Write ``{file name: contents}`` into *folder* as one set; leave every other file alone.

    Contents are text (written as UTF-8), bytes, or a function that writes text into the open file it is given.
    All files are written to hidden temporary files in *folder* first (and synced to disk); only when every one is
    complete are they renamed over their targets, each target's previous version kept as a hidden hard link until
    the whole set is in place.  On any failure, Ctrl-C included, the files already replaced are restored, the
    temporary files removed and *error* is raised (KeyboardInterrupt is re-raised as it is): the folder holds the
    previous set, never a mix.  A symbolic link at a target name is replaced by the regular file: its destination
    is never opened or written.

    Parameters
    ----------
    folder : str or os.PathLike
        The folder written into.
    files : mapping of str to str, bytes or callable
        File name (inside *folder*) -> contents: text, bytes, or a function that writes text into an open file.
    error : type of Exception
        The exception class raised on a failure (default :class:`~fdi_symbolic.errors.FDIError`).

    Returns
    -------
    list of pathlib.Path
        The files written, in the order of *files*.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> (d / "mine.txt").write_text("keep")
    4
    >>> _ = write_files(d, {"gen.txt": "new", "gen.bin": b"\\x00"})
    >>> sorted(p.name for p in d.iterdir())
    ['gen.bin', 'gen.txt', 'mine.txt']
    """
    return write_file_sets({folder: files}, error)


def write_file(path: str | os.PathLike, data: FileData, error: type[Exception] = FDIError) -> Path:
    """Write one file atomically (:func:`write_files` with a set of one); return its path.

    Parameters
    ----------
    path : str or os.PathLike
        The file written (its folder is created if needed).
    data : str, bytes or callable
        The contents: text, bytes, or a function that writes text into an open file.
    error : type of Exception
        The exception class raised on a failure (default :class:`~fdi_symbolic.errors.FDIError`).

    Examples
    --------
    >>> import tempfile, os
    >>> p = write_file(os.path.join(tempfile.mkdtemp(), "t.csv"), lambda fh: fh.write("a,b\\n"))
    >>> p.read_text()
    'a,b\\n'
    """
    try:
        p = Path(path)
    except TypeError:
        raise error(f"expected a file path, got {type(path).__name__}") from None
    if p.name in ("", ".", ".."):
        raise error(f"{str(p)!r} is not a file path")
    return write_files(p.parent, {p.name: data}, error)[0]


def save_figure(fig: Any, path: str | os.PathLike, dpi: int = 110, error: type[Exception] = FDIError) -> Path:
    """Save a matplotlib figure through :func:`write_file`: rendered into memory (the format from the suffix,
    default PNG), then written atomically; a link at *path* is replaced, never written through.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure saved.
    path : str or os.PathLike
        The file written; its suffix picks the format (PNG when it has none).
    dpi : int
        Resolution, in dots per inch (default 110).
    error : type of Exception
        The exception class raised on a failure (default :class:`~fdi_symbolic.errors.FDIError`).

    Returns
    -------
    pathlib.Path
        The file written.

    Examples
    --------
    >>> import tempfile, os, matplotlib
    >>> matplotlib.use("Agg")
    >>> import matplotlib.pyplot as plt
    >>> fig = plt.figure()
    >>> save_figure(fig, os.path.join(tempfile.mkdtemp(), "f.png")).read_bytes()[:4]
    b'\\x89PNG'
    >>> plt.close(fig)
    """
    if not callable(getattr(fig, "savefig", None)):
        raise error(f"save_figure needs a matplotlib figure, got {type(fig).__name__}")
    suffix = Path(path).suffix.lstrip(".").lower()
    buf = io.BytesIO()
    fig.savefig(buf, format=suffix or "png", dpi=dpi)
    return write_file(path, buf.getvalue(), error)


def write_file_sets(sets: Mapping[str | os.PathLike, Mapping[str, FileData]],
                    error: type[Exception] = FDIError) -> list[Path]:
    """Write several folders' sets of files (``{folder: {file name: contents}}``) as one transaction.

    Every folder is checked (created if needed) and every file staged before any target is replaced; a failure
    restores every target already replaced, in every folder, as :func:`write_files` does for one.

    Parameters
    ----------
    sets : mapping of path to mapping of str to str, bytes or callable
        Folder -> {file name: contents}, each set as for :func:`write_files`.
    error : type of Exception
        The exception class raised on a failure (default :class:`~fdi_symbolic.errors.FDIError`).

    Returns
    -------
    list of pathlib.Path
        The files written, folder by folder.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> [p.name for p in write_file_sets({d / "a": {"x.txt": "1"}, d / "b": {"x.txt": "2"}})]
    ['x.txt', 'x.txt']
    """
    if not isinstance(sets, Mapping):
        raise error(f"expected {{folder: {{file name: contents}}}}, got {type(sets).__name__}")
    targets: list[tuple[Path, FileData]] = []
    seen: set[Path] = set()
    for folder, files in sets.items():
        if not isinstance(files, Mapping):
            raise error(f"files for {str(folder)!r} must be a mapping {{file name: contents}}, "
                        f"got {type(files).__name__}")
        for fname, data in files.items():
            if not isinstance(fname, str) or not fname or "/" in fname or os.sep in fname or fname in (".", ".."):
                raise error(f"file name {fname!r} is not a plain file name")
            if not isinstance(data, (str, bytes)) and not callable(data):
                raise error(f"contents of {fname!r} must be text, bytes or a function writing to a file, "
                            f"got {type(data).__name__}")
    for folder, files in sets.items():
        out = writable_dir(folder, "output folder", error)
        for fname, data in files.items():
            target = out / fname
            if target.is_dir() and not target.is_symlink():
                raise error(f"{str(target)!r} is a folder: cannot replace it with a generated file")
            key = Path(os.path.realpath(out)) / fname
            if key in seen:
                raise error(f"{str(target)!r} is named twice in one set of files")
            seen.add(key)
            targets.append((target, data))
    _commit(targets, error)
    return [t for t, _ in targets]


def _fill(fd: int, data: FileData) -> None:
    """Write *data* into the new temporary file *fd* and sync it to disk."""
    if isinstance(data, bytes):
        with os.fdopen(fd, "wb") as fb:
            fb.write(data)
            fb.flush()
            os.fsync(fb.fileno())
        return
    with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
        if isinstance(data, str):
            fh.write(data)
        else:
            data(fh)
        fh.flush()
        os.fsync(fh.fileno())


def _backup(target: Path) -> tuple[Path | None, bool]:
    """Keep the current *target* (the link itself when it is a symbolic link) under a hidden name beside it.

    Returns ``(backup, moved)``: a hard link when the file system allows one (the target stays in place), else the
    target renamed (``moved``); ``(None, False)`` when there is no target yet.
    """
    if not os.path.lexists(target):
        return None, False
    for _ in range(100):
        bak = target.parent / f".{target.name}.{secrets.token_hex(6)}.bak"
        try:
            os.link(target, bak, follow_symlinks=False)
            return bak, False
        except FileExistsError:
            continue
        except (OSError, NotImplementedError):
            if os.path.lexists(bak):
                raise
            os.rename(target, bak)      # no hard links here: move it aside (restored on failure)
            return bak, True
    raise FileExistsError(17, "cannot find a free name for a backup", str(target))  # pragma: no cover


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:     # pragma: no cover - platforms without directory handles
        return
    try:
        os.fsync(fd)
    except OSError:     # pragma: no cover - file systems that do not sync folders
        pass
    finally:
        os.close(fd)


def _unlink(p: Path | None) -> None:
    if p is None:
        return
    try:
        p.unlink()
    except FileNotFoundError:
        pass


def _commit(targets: list[tuple[Path, FileData]], error: type[Exception]) -> None:
    """Stage every file, then replace the targets; on failure restore the replaced ones from their backups."""
    umask = os.umask(0)
    os.umask(umask)
    temps: list[tuple[Path, Path]] = []
    changed: list[tuple[Path, Path | None]] = []      # targets replaced (or moved aside), with their backups
    spare: list[Path] = []                            # backups of targets not (yet) replaced
    try:
        for target, data in targets:
            fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
            temps.append((target, Path(tmp)))
            _fill(fd, data)
            os.chmod(tmp, 0o666 & ~umask)
        for target, tmp in temps:
            bak, moved = _backup(target)
            if moved:
                changed.append((target, bak))
            elif bak is not None:
                spare.append(bak)
            os.replace(tmp, target)
            if not moved:
                changed.append((target, bak))
                if bak is not None:
                    spare.remove(bak)
    except BaseException as exc:
        lost = _rollback(changed)
        for _, tmp in temps:
            _unlink(tmp)
        for bak in spare:
            _unlink(bak)
        if isinstance(exc, OSError):
            folders = sorted({str(t.parent) for t, _ in targets})
            where = folders[0] if len(folders) == 1 else ", ".join(folders)
            kept = ("the previous files are unchanged" if not lost else
                    "could not restore " + ", ".join(f"{str(t)!r} (its previous version is {str(b)!r})"
                                                     for t, b in lost))
            raise error(f"cannot write {where!r}: {exc.strerror or exc}; {kept}") from None
        raise
    for _, bak in changed:
        _unlink(bak)
    for folder in {t.parent for t, _ in targets}:
        _fsync_dir(folder)


def _rollback(changed: list[tuple[Path, Path | None]]) -> list[tuple[Path, Path]]:
    """Put back the previous version of every replaced target (newest first); return those that could not be."""
    lost = []
    for target, bak in reversed(changed):
        try:
            if bak is None:
                _unlink(target)     # it did not exist before
            else:
                os.replace(bak, target)
        except OSError:
            if bak is not None:
                lost.append((target, bak))
    return lost
