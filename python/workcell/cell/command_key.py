"""The cell's command key: the one reader of a key file in Python, and the MAC of a command.

The controller checks an optional HMAC-SHA256 on every CONTROLLER_COMMAND (rt_controller
--command-key FILE). The byte rule, the same in C++ (OpenSSL) and here: the key is the file's
bytes exactly as stored (no newline stripped, no decoding), the MAC is HMAC-SHA256 under it over
the packet encoded with mac_length 0 and mac empty; the packet sent carries mac_length 32 and the
MAC. A key anyone else can read is no key, so the file is refused unless it is a regular file of
this user that neither group nor others may read or write (mode 0600 or 0400), with at least
MIN_KEY_BYTES bytes (a SHA-256 key shorter than its output weakens it). docs/safety.md.

    head -c 32 /dev/urandom > cell.key && chmod 600 cell.key
"""
from __future__ import annotations

import hashlib
import hmac
import os
import stat

MIN_KEY_BYTES = 32
# More than any key needs; a larger file is something else given by mistake (not read whole).
MAX_KEY_BYTES = 4096
MAC_BYTES = hashlib.sha256().digest_size


class KeyFileError(ValueError):
    """A key file that cannot be used; the message names the file and what is wrong."""


def read_key_file(path) -> bytes:
    """The key in `path` (its bytes); KeyFileError when missing, not this user's, readable or
    writable by group/others, or shorter than MIN_KEY_BYTES."""
    path = os.fspath(path)
    try:
        # O_NOFOLLOW: the file itself is checked, not where a link points; the checks run on the
        # open descriptor, so the file cannot be swapped between the check and the read.
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0))
    except OSError as error:
        raise KeyFileError(f"the command key {path}: {error.strerror}") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise KeyFileError(f"the command key {path} is not a regular file")
        if info.st_uid != os.getuid():
            raise KeyFileError(f"the command key {path} belongs to uid {info.st_uid}, not to this user "
                               f"(uid {os.getuid()})")
        if info.st_mode & 0o077:
            raise KeyFileError(f"the command key {path} has mode {stat.S_IMODE(info.st_mode):04o}: group or "
                               f"others may use it; chmod 600 {path}")
        if info.st_size > MAX_KEY_BYTES:
            raise KeyFileError(f"the command key {path} has {info.st_size} bytes: not a key (at most "
                               f"{MAX_KEY_BYTES})")
        key = os.read(fd, MAX_KEY_BYTES + 1)
    finally:
        os.close(fd)
    if len(key) < MIN_KEY_BYTES:
        raise KeyFileError(f"the command key {path} has {len(key)} bytes, fewer than {MIN_KEY_BYTES}: "
                           f"make one with head -c 32 /dev/urandom > {path}")
    return key


def mac_of(command, key: bytes) -> bytes:
    """HMAC-SHA256 of `command` encoded with mac_length 0 and mac empty (the command is left so)."""
    command.mac_length, command.mac = 0, b""
    return hmac.new(key, command.encode(), hashlib.sha256).digest()


def sign(command, key: bytes):
    """Put the MAC in `command` (mac_length 32, mac); returns the command."""
    mac = mac_of(command, key)
    command.mac_length, command.mac = len(mac), mac
    return command


def verify(command, key: bytes) -> bool:
    """Whether `command` carries the right MAC (as the controller checks it); `command` unchanged."""
    mac, length = command.mac, command.mac_length
    try:
        return length == MAC_BYTES and hmac.compare_digest(bytes(mac), mac_of(command, key))
    finally:
        command.mac_length, command.mac = length, mac
