"""Writing an output file so that a crash, a kill or a full disk never leaves a half-written one.

Every command that writes a file (plans, cost models, mission exports, run reports, result lines,
plots, the experiment tables) goes through :func:`write_atomic` or :func:`atomic_open`: the bytes go
to a temporary file in the same directory, are flushed and ``fsync``-ed, and only then
``os.replace`` puts the file in place (atomic on POSIX: a reader sees the old file or the new one,
never a mixture or an empty file). A failed write (ENOSPC, EIO, EDQUOT, a read-only directory)
removes the temporary file, keeps the old file and raises :class:`OutputError` with the reason (exit
2 at the CLI). :func:`refuse_clobber` refuses an output that is one of the command's own inputs
(``comap-gcs plan s.yaml -o s.yaml``) before any work is done.

It sits in ``common`` because every package that writes (``gcs``, ``companion``, ``sitl_mock``,
``experiments``, ``deploy``) may import ``common`` and no other package they all share: it is the
one write seam, as :func:`common.inputs.read_bounded` is the one read. No socket, clock or thread.
"""

from __future__ import annotations

import contextlib
import errno
import io
import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, Any

from common.errors import ComapError

__all__ = ["OutputError", "atomic_open", "ensure_dir", "refuse_clobber", "same_file", "savefig_atomic",
           "write_atomic"]

_HINTS = {
    errno.ENOSPC: "the disk is full",
    errno.EDQUOT: "the disk quota is exceeded",
    errno.EIO: "an I/O error",
    errno.EROFS: "the file system is read-only",
}


class OutputError(ComapError):
    """An output file could not be written (the old one, if any, is kept) or would replace an input."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_MODE = 0o666 & ~_umask()


def same_file(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
    """``a`` and ``b`` name the same file (one inode, through links), or the same path once resolved."""
    try:
        return os.path.samefile(a, b)
    except (OSError, ValueError):
        try:
            return Path(a).resolve() == Path(b).resolve()
        except (OSError, ValueError, RuntimeError):
            return False


def refuse_clobber(output: str | os.PathLike[str], inputs: Iterable[str | os.PathLike[str]], flag: str
                   ) -> None:
    """:class:`OutputError` if writing ``output`` would replace one of ``inputs``."""
    for src in inputs:
        if same_file(output, src):
            raise OutputError(f"{flag} {os.fspath(output)}: is an input of this command ({os.fspath(src)}); "
                              "write the output elsewhere")


def ensure_dir(path: str | os.PathLike[str]) -> Path:
    """``path`` as a directory (made with its parents); :class:`OutputError` if it cannot be one."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputError(f"{out}: exists and is not a directory") from None
    except OSError as exc:
        raise _failed(out, exc) from None
    return out


def _failed(path: Path, exc: OSError) -> OutputError:
    hint = _HINTS.get(exc.errno or 0)
    why = exc.strerror or str(exc)
    extra = f" ({hint})" if hint and hint not in why.lower() else ""
    return OutputError(f"cannot write {path}: {why}{extra}; nothing was replaced")


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w", *, encoding: str | None = "utf-8"
                ) -> Iterator[IO[Any]]:
    """A file to write ``path`` through: it appears at ``path`` complete when the block ends without
    an exception, and not at all (the old file kept) otherwise. ``mode`` is ``"w"`` or ``"wb"``."""
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    target = Path(path)
    if target.is_dir():
        raise OutputError(f"cannot write {target}: it is a directory")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name[:100]}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:
        raise _failed(target, exc) from None
    try:
        try:
            old_mode = os.stat(target).st_mode & 0o7777
        except OSError:
            old_mode = _MODE
        os.fchmod(fd, old_mode)
        fh: IO[Any] = os.fdopen(fd, mode, encoding=None if "b" in mode else encoding)
    except BaseException:
        os.close(fd)
        _unlink(tmp)
        raise
    try:
        with fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except OSError as exc:
        _unlink(tmp)
        raise _failed(target, exc) from None
    except BaseException:
        _unlink(tmp)
        raise
    _fsync_dir(target.parent)


def write_atomic(path: str | os.PathLike[str], data: str | bytes) -> None:
    """Write all of ``data`` to ``path`` atomically (see the module docstring)."""
    if isinstance(data, str):
        with atomic_open(path, "w") as fh:
            fh.write(data)
    else:
        with atomic_open(path, "wb") as fh:
            fh.write(data)


def savefig_atomic(fig: Any, path: str | os.PathLike[str], **kwargs: Any) -> None:
    """``fig.savefig(path, **kwargs)`` through :func:`write_atomic` (format from the suffix, else PNG)."""
    suffix = Path(path).suffix.lstrip(".").lower()
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format=kwargs.pop("format", suffix or "png"), **kwargs)
    except ValueError as exc:  # an unknown format
        raise OutputError(f"cannot write {os.fspath(path)}: {exc}") from None
    write_atomic(path, buf.getvalue())


def _unlink(path: str) -> None:
    with contextlib.suppress(OSError):
        os.unlink(path)


def _fsync_dir(directory: Path) -> None:
    """Make the rename itself durable (best effort: not every file system allows it)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
