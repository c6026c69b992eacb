"""A run's output files, written as one set: whole or absent.

The files are written into a fresh folder beside the output directory (``.<name>.tmp-*``), then
that folder takes the output directory's place: a failure at any point (a full disk, a crash in a
figure) leaves the old set as it was and nothing of the new one. An output directory that holds the
user's own files too (or is the current folder) is never moved: the new files are renamed into it
once all are written. Files and folders get the usual permissions (the umask), not the private
ones of :mod:`tempfile`. Temporary folders left by a killed run are removed by the next run into
the same directory once older than an hour.
"""

from __future__ import annotations

import glob
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from .errors import InputError

OUTPUT_NAMES = frozenset({"trajectory.csv", "tire_marks.csv", "summary.json", "trajectory.png", "inputs.csv",
                          "reconstruction.png"})
"""Every file a run writes into ``--out`` (simulate and reconstruct): the previous set, replaced whole."""


def umask() -> int:
    """The process's umask (read by setting it, then restoring it)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def check_out_dir(out: str | Path, option: str = "--out") -> Path:
    """Refuse, before any work, an output directory that cannot be written.

    It must be a directory or not exist yet; its nearest existing parent must be a directory that
    the user can write.

    Raises
    ------
    InputError
        Naming the option and the path.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{option} = {str(out)!r}: is a file; expected a directory (new or of a previous run)",
                         field=option)
    parent = out.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(f"{option} = {str(out)!r}: {str(parent)!r} is a file; expected a directory path",
                         field=option)
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"{option} = {str(out)!r}: cannot write in {str(parent)!r} (permission denied)",
                         field=option)
    if out.is_dir() and not os.access(out, os.W_OK | os.X_OK):
        raise InputError(f"{option} = {str(out)!r}: cannot write in it (permission denied)", field=option)
    return out


def check_out_file(path: str | Path, option: str) -> Path:
    """Refuse, before any work, an output file that cannot be written (a directory, below a file, no
    permission)."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{option} = {str(path)!r}: is a directory; expected a file name", field=option)
    check_out_dir(path.parent if str(path.parent) else Path("."), option)
    if path.exists() and not os.access(path, os.W_OK):
        raise InputError(f"{option} = {str(path)!r}: cannot be written (permission denied)", field=option)
    return path


def write_set(out: str | Path, files: dict[str, Callable[[Path], None]]) -> dict[str, Path]:
    """Write ``files`` (name -> writer of that path) as one set into the directory ``out``.

    Every file is written into a fresh folder first. A new ``out``, or one that holds only a previous
    run's outputs, is then replaced by that folder in two renames: ``out`` is at every moment the old
    set, absent, or the new set. An ``out`` that also holds other files (the user's), or that is the
    current folder, is never moved: the new files are renamed into it one by one (each whole) and
    the previous run's other outputs removed.

    Returns
    -------
    dict
        Name -> final path, in the order given.
    """
    given = out = Path(out)
    if out.is_symlink():  # the set goes where the link points; the link stays
        out = Path(os.path.realpath(out))
    out = out.absolute()
    out.parent.mkdir(parents=True, exist_ok=True)
    _clean_orphans(out)
    swap = not out.exists() or (_only_outputs(out) and not _holds_cwd(out))
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-" if swap else ".tmp-", dir=out.parent if swap else out))
    try:
        os.chmod(work, 0o777 & ~umask())
        for name, write in files.items():
            write(work / name)
        (_swap if swap else _merge)(work, out)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    return {name: given / name for name in files}


ORPHAN_AGE_S = 3600.0
"""Age after which a set's temporary folder (beside ``--out`` or in it) is left from a killed run,
and removed (it only ever holds a run's outputs)."""


def _clean_orphans(out: Path) -> None:
    """Remove ``.<name>.tmp-*`` and ``.<name>.old-*`` beside ``out``, and ``.tmp-*`` in it, older than an hour."""
    now = time.time()
    beside = (f".{out.name}.tmp-", f".{out.name}.old-")
    entries = [e for e in out.parent.glob(f".{glob.escape(out.name)}.*-*") if e.name.startswith(beside)]
    if out.is_dir():
        entries += list(out.glob(".tmp-*"))
    for entry in entries:
        try:
            if entry.is_dir() and not entry.is_symlink() and now - entry.lstat().st_mtime > ORPHAN_AGE_S:
                shutil.rmtree(entry, ignore_errors=True)
        except OSError:
            continue


def _only_outputs(out: Path) -> bool:
    """Whether the directory ``out`` holds nothing but a run's outputs (and its temporary folders)."""
    return all(e.name in OUTPUT_NAMES or e.name.startswith(".tmp-") for e in out.iterdir())


def _holds_cwd(out: Path) -> bool:
    """Whether ``out`` is the current folder or one of its parents (never moved from under it)."""
    here, there = Path.cwd().resolve(), out.resolve()
    return here == there or there in here.parents


def _swap(new: Path, out: Path) -> None:
    """Put the folder ``new`` at ``out`` (absent, or holding only a previous run's outputs)."""
    if not out.exists():
        os.rename(new, out)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
    os.rmdir(old)
    os.rename(out, old)  # from here until the next rename, out is absent: never a mix of two sets
    try:
        os.rename(new, out)
    except BaseException:
        os.rename(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)


def _merge(new: Path, out: Path) -> None:
    """Move the files of ``new`` (a folder inside ``out``) into ``out``; remove the previous run's
    outputs that the new set does not have."""
    names = {e.name for e in new.iterdir()}
    for name in sorted(names):
        os.replace(new / name, out / name)
    for name in OUTPUT_NAMES - names:
        (out / name).unlink(missing_ok=True)
    new.rmdir()


def text_writer(text: str) -> Callable[[Path], None]:
    """A writer of ``text`` for :func:`write_set` (inside the set's folder: no temporary name needed)."""
    def write(path: Path) -> None:
        with open(path, "w", newline="", encoding="utf-8") as fh:
            fh.write(text)
    return write


def figure_writer(make: Callable[[], object]) -> Callable[[Path], None]:
    """A writer of the matplotlib figure ``make()`` as a PNG."""
    def write(path: Path) -> None:
        make().savefig(path, dpi=120)
    return write


def atomic_savefig(fig: object, path: Path) -> None:
    """Save the matplotlib ``fig`` as a PNG at ``path`` under a temporary name beside it, then rename it
    (never a half-written figure under the final name; the mode by the umask)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".png")
    os.close(fd)
    try:
        os.chmod(tmp, 0o666 & ~umask())
        fig.savefig(tmp, dpi=120)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
