"""Writing files so that an interrupted run never leaves one half written."""

import contextlib
import os
import secrets
import stat
import typing
from pathlib import Path


@contextlib.contextmanager
def atomic_write(path) -> typing.Iterator[str]:
    """Yields a temporary path in ``path``'s folder to write to, then renames
    it to ``path`` (``os.replace``: readers see the old file or the new one,
    never a part). On an exception the temporary file is removed and
    ``path`` is left as it was.

    The temporary name keeps ``path``'s suffix, so writers that pick a
    format from it (matplotlib, imageio) work. The file gets the mode a
    plain ``open(path, "w")`` would give it: that of the file it replaces,
    or 0o666 less the process umask for a new one.
    """
    path = Path(os.fspath(path))
    temporary = path.absolute().parent / (
        f".{path.stem}-{secrets.token_hex(4)}.tmp{path.suffix}"
    )
    # Created with the mode a new file gets (the kernel applies the umask).
    os.close(os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    try:
        yield str(temporary)
        with contextlib.suppress(FileNotFoundError):
            os.chmod(temporary, stat.S_IMODE(os.stat(path).st_mode))
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
        raise


def write_text(path, text: str) -> None:
    """Writes ``text`` (UTF-8) to ``path`` atomically (:func:`atomic_write`)."""
    with atomic_write(path) as temporary:
        Path(temporary).write_text(text, encoding="utf-8")


def write_bytes(path, data: bytes) -> None:
    """Writes ``data`` to ``path`` atomically (:func:`atomic_write`)."""
    with atomic_write(path) as temporary:
        Path(temporary).write_bytes(data)
