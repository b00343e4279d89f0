"""workcell.files: the one way the project writes a file that others read later (learned models,
demonstration indexes, templates, scenes, results, plots, CSV): whole or not at all.

A process killed while writing (kill -9, power loss, a full disk) must not leave half a file
that the next reader takes for a whole one. So the content goes to a temporary file in the same
folder (the same file system, which rename(2) needs), is flushed to the disk (fsync), and then
replaces the target in one rename(2), which POSIX makes atomic: a reader sees the old file or the
new one, never a mix; the folder is fsynced too so that the rename itself survives a crash. A
failure on the way removes the temporary file and leaves the old target as it was.

    write_atomically(path, text_or_bytes)
    save_figure(fig, path, dpi=110)       # a matplotlib figure, its format from the suffix
    with atomic_path(path) as tmp:        # for writers that want a file name (np.savetxt)
        np.savetxt(tmp, rows)

The temporary file is `.NAME.XXXXXXXX.tmp` beside the target: hidden, and ending in .tmp so that
no reader's pattern (*.yaml, *.lcmlog) takes one that a killed writer left behind.

Streams that grow while a process runs (a log being recorded, a process's output) are not files
of this kind: they are appended to, and their readers handle a cut end (workcell.logfile).
"""
from __future__ import annotations

import contextlib
import os
import secrets
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path):
    """A temporary path beside `path` to write to; on a normal exit it is fsynced and renamed
    over `path`, on an exception removed. Yields a Path."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_folder(path.parent)


def write_atomically(path, data, encoding="utf-8") -> Path:
    """Write `data` (str, encoded with `encoding`, or bytes) to `path` whole or not at all;
    returns the path."""
    payload = data.encode(encoding) if isinstance(data, str) else bytes(data)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(payload)
    return Path(path)


def save_figure(figure, path, **savefig_options) -> Path:
    """A matplotlib figure into `path` atomically, in the format its suffix names (.png, .pdf)."""
    import matplotlib
    path = Path(path)
    fmt = path.suffix.lstrip(".") or matplotlib.rcParams["savefig.format"]  # as savefig(path) chooses
    with atomic_path(path) as tmp:
        figure.savefig(tmp, format=fmt, **savefig_options)
    return path


def _fsync_folder(folder):
    """Make a rename in `folder` durable (Linux needs the folder's own fsync for that)."""
    try:
        fd = os.open(folder if str(folder) else ".", os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return  # a folder we may not open for reading: the rename is done, only not yet durable
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems refuse fsync on a folder; the rename stands
    finally:
        os.close(fd)
