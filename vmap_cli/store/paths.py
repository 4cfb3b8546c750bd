"""The paths a user names for output (files, folders), checked before any work starts.

Each check refuses in one line naming the flag and the path: what the user gave that no file
or folder can be (a FIFO, a symbolic link to nothing, a path under a file, a name too long)
is bad input (a ConfigError, exit 2); where the file system refuses this user (permissions,
a read-only mount), the machine's refusal (an OSError, exit 1). Unchecked, each would fail at
the end of a long job, in the file system's words.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from envs.validation import fail


def check_writable_file(flag: str, path: Path, suffixes: tuple[str, ...]) -> None:
    """A file to be written later: its suffix, and a folder for it that is (or can be made) writable, now."""
    if path.suffix.lower() not in suffixes:
        fail(flag, str(path), f"the file must end in {' or '.join(suffixes)}")
    if path.is_dir():
        fail(flag, str(path), "it is a folder")
    folder = next((p for p in (path.parent, *path.parent.parents) if p.exists()), Path("."))
    if not folder.is_dir():
        fail(flag, str(path), f"{folder} is a file, not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise unwritable(flag, folder)


NAME_MAX = 255
"""The longest file name, in bytes, that Linux's file systems take (ext4, XFS, btrfs, tmpfs)."""


def entry_kind(path: Path) -> str | None:
    """What ``path`` itself is (a symbolic link is not followed): None where nothing is, else "a file", ..."""
    try:
        mode = path.lstat().st_mode
    except (FileNotFoundError, NotADirectoryError):
        return None
    if stat.S_ISREG(mode):
        return "a file"
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISLNK(mode):
        return "a symbolic link"
    return "a FIFO" if stat.S_ISFIFO(mode) else "a device or socket"


def check_out_folder(flag: str, path: Path) -> None:
    """A folder to write into, made if missing: refused now, naming it, where no folder can be.

    What the user gave (a FIFO, a symbolic link to nothing, a path under a file, a name longer
    than a file name may be) is bad input, exit 2; where the file system refuses this user, the
    machine's refusal, exit 1. Unchecked, each would fail when the folder is made, in the file
    system's words ("File exists" for a symbolic link loop), as the machine's error.
    """
    if too_long := [part for part in path.parts if len(os.fsencode(part)) > NAME_MAX]:
        fail(flag, str(path), f"the name {too_long[0][:40]}... is longer than a file name may be ({NAME_MAX} bytes)")
    kind = entry_kind(path)
    if kind == "a symbolic link" and not path.exists():
        fail(flag, str(path), "it is a symbolic link to nothing (a loop, or its target is gone)")
    if kind is not None and not path.is_dir():
        fail(flag, str(path), f"it is {kind}, not a folder")
    folder = next((p for p in (path, *path.parents) if p.exists()), Path("."))
    if not folder.is_dir():
        fail(flag, str(path), f"{folder} is {entry_kind(folder) or 'no folder'}, not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise unwritable(flag, folder)


REFUSED_BY_THE_MACHINE = (errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT)
"""The errors of making a file or folder that are the machine's refusal (exit 1), not a bad value (exit 2)."""


def unwritable(flag: str, folder: Path) -> OSError:
    """The error for a folder this user may not write in: the machine's refusal, exit 1 as for a full disk.

    The value itself may be fine (the same command works where the user may write), so it is an
    OSError, not a ConfigError; it says whether the file system is read-only or the folder's
    permissions refuse this user.
    """
    if os.statvfs(folder).f_flag & os.ST_RDONLY:
        return OSError(errno.EROFS, f"{flag} is on a read-only file system", str(folder))
    return PermissionError(errno.EACCES, f"this user may not write in {flag}", str(folder))
