"""Reading the user's input files: regular files only, within a size limit, UTF-8 text.

A path that is a directory, a device (``/dev/zero``), a FIFO or a socket is refused before a byte
is read (a FIFO is opened without blocking), and so is a file larger than the limit; a decoding
error is the same one-line :class:`InputError` as any other bad input.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from .errors import InputError

MAX_INPUT_BYTES = 50_000_000
"""Largest input file read (50 MB): no survey, video track or EDR file comes near it."""


def read_text(path: str | Path, field: str, *, limit: int | None = None, encoding: str = "utf-8",
              prefix: str = "") -> str:
    """The text of the regular file ``path``.

    Parameters
    ----------
    path : str or Path
        The file.
    field : str
        The key (or path) reported as the error's field.
    limit : int, keyword-only
        Largest size in bytes (default :data:`MAX_INPUT_BYTES`).
    encoding : str, keyword-only
        ``"utf-8"``, or ``"utf-8-sig"`` to drop a byte-order mark.
    prefix : str, keyword-only
        Put before the message (``"evidence.track.file = 'a.csv': "``).

    Raises
    ------
    InputError
        The file is missing, not a regular file, unreadable, too large or not valid text.
    """
    path = Path(path)
    limit = MAX_INPUT_BYTES if limit is None else limit

    def fail(why: str) -> InputError:
        return InputError(f"{prefix}{path}: {why}", field=field)

    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
    except FileNotFoundError:
        raise fail("file not found") from None
    except IsADirectoryError:
        raise fail("is a directory; expected a file") from None
    except OSError as exc:
        raise fail(f"cannot open ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise fail("is a directory; expected a file")
        if not stat.S_ISREG(st.st_mode):
            raise fail("is not a regular file (a device, FIFO or socket); expected a file")
        if st.st_size > limit:
            raise fail(f"is {st.st_size} bytes; expected at most {limit} bytes")
        chunks, size = [], 0
        while True:
            try:
                b = os.read(fd, 1 << 20)
            except BlockingIOError:  # pragma: no cover - a regular file never blocks
                continue
            if not b:
                break
            size += len(b)
            if size > limit:  # the file grew while read
                raise fail(f"is more than {limit} bytes; expected at most {limit} bytes")
            chunks.append(b)
    except OSError as exc:
        if exc.errno == errno.EISDIR:
            raise fail("is a directory; expected a file") from None
        raise fail(f"cannot read ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
    data = b"".join(chunks)
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise fail(f"not UTF-8 text (byte 0x{data[exc.start]:02x} on line {line}); expected a file saved as "
                   f"UTF-8") from None
