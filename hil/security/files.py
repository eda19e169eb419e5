"""Small files that must be whole and private: atomic writes (a temporary file in the same
directory, then `os.replace`) and an ssh-like check of a secret file's mode."""

from __future__ import annotations

import contextlib
import os
import stat
from pathlib import Path


class SecurityFileError(ValueError):
    """A key, secret or state file that cannot be used. Its message names the file and the
    reason, never a secret (a ValueError, so the CLI prints it as one line)."""


def atomic_write(path: str | os.PathLike, data: bytes, *, mode: int = 0o600, fsync: bool = True,
                 overwrite: bool = True) -> None:
    """Write `data` to `path` so that a reader sees the old file or the new one, never a part.

    The bytes go to a temporary file in the same directory, created with `mode` (0600 by
    default; set with fchmod, so the umask cannot loosen or tighten it), then `os.replace`
    puts it in place (or `os.link`, with overwrite=False, which fails if `path` exists:
    FileExistsError). fsync=True flushes the file and its directory, so the write also
    survives a power loss; without it, it survives the process's death (SIGKILL) only."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), mode)
    try:
        try:
            os.fchmod(fd, mode)
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            if fsync:
                os.fsync(fd)
        finally:
            os.close(fd)
        if overwrite:
            os.replace(tmp, path)
        else:
            os.link(tmp, path)        # atomic, and refuses an existing path
            os.unlink(tmp)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    if fsync:
        _fsync_dir(path.parent)


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass                          # some file systems refuse a directory's fsync
    finally:
        os.close(fd)


def read_private(path: str | os.PathLike, what: str = "key file",
                 error: type[SecurityFileError] = SecurityFileError) -> bytes:
    """The bytes of a file that only its owner may read or write, like ssh's private keys.

    The file is opened first and its mode read from the open descriptor (no window between the
    check and the read). Any permission bit for the group or others refuses it, with the command
    that fixes it: "key file F is readable by others (mode 0644); chmod 600 F". Errors are
    `error` (a SecurityFileError)."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except FileNotFoundError:
        raise error(f"{what} {path}: no such file") from None
    except OSError as e:
        raise error(f"{what} {path}: cannot open it ({e.strerror})") from None
    with os.fdopen(fd, "rb") as f:
        st = os.fstat(f.fileno())
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{what} {path}: not a regular file")
        problem = too_open(st.st_mode)
        if problem:
            raise error(f"{what} {path} is {problem} (mode {stat.S_IMODE(st.st_mode):04o}); "
                                    f"chmod 600 {path}")
        return f.read()


def too_open(mode: int) -> str | None:
    """What is wrong with a secret file's `mode` ("readable by others", ...), or None for 0600 or
    tighter. Others are named before the group, reading before writing."""
    for bit, who, how in ((stat.S_IROTH, "others", "readable"), (stat.S_IWOTH, "others", "writable"),
                          (stat.S_IXOTH, "others", "executable"), (stat.S_IRGRP, "its group", "readable"),
                          (stat.S_IWGRP, "its group", "writable"), (stat.S_IXGRP, "its group", "executable")):
        if mode & bit:
            return f"{how} by {who}"
    return None
