"""The run's secret, from the launcher to each process it starts, through an inherited pipe.

The launcher makes one secret per run (the emulated CAN bus serves only the run's processes:
``can/remote_server.py``). It reaches a child neither on its command line (``/proc/PID/cmdline``: every
local user) nor in its environment (``/proc/PID/environ``: every process of the same user, for the
child's whole life): :func:`secret_pipe` writes it into a pipe whose read end the child inherits
(``pass_fds``), its number in ``PHD_RUN_SECRET_FD``; :func:`given_secret` reads it once, closes the
descriptor and keeps the secret in this process's memory only.

``PHD_RUN_SECRET`` in the environment is still read when no pipe is given (a bus server or a tool
started by hand, outside a launcher).
"""

from __future__ import annotations

import os
import stat

RUN_SECRET_FD_ENV = "PHD_RUN_SECRET_FD"  # the descriptor the launcher's child reads the secret from
RUN_SECRET_ENV = "PHD_RUN_SECRET"  # the secret itself, for a process started outside a launcher

_read: dict[str, str] = {}  # descriptor number -> its secret (a pipe reads once)


def secret_pipe(secret: str) -> int:
    """A pipe holding ``secret`` (written and closed at once: a secret fits the pipe's buffer), its read end,
    inheritable: to pass with ``Popen(pass_fds=(fd,))`` and ``PHD_RUN_SECRET_FD=fd``, and to close after it."""
    r, w = os.pipe()
    try:
        os.write(w, secret.encode())
    finally:
        os.close(w)
    return r


def child_env(env: dict, fd: int) -> dict:
    """``env`` for a child that reads the run's secret from ``fd``: the descriptor's number, never the secret."""
    out = {k: v for k, v in env.items() if k != RUN_SECRET_ENV}
    out[RUN_SECRET_FD_ENV] = str(fd)
    return out


def given_secret(environ=os.environ) -> str:
    """The run's secret as given to this process: from the pipe ``PHD_RUN_SECRET_FD`` names (read on the first
    call, then closed), else ``PHD_RUN_SECRET``; '' when neither (or the descriptor is not readable)."""
    fd = environ.get(RUN_SECRET_FD_ENV, "")
    if not fd:
        return environ.get(RUN_SECRET_ENV, "")
    if fd not in _read:
        secret = _read_pipe(fd)
        if not secret:
            return ""
        _read[fd] = secret
    return _read[fd]


def _read_pipe(fd_text: str) -> str:
    """The secret in the pipe ``fd_text`` names, closed after; '' for anything else there (a number inherited
    by a process the launcher did not start may name another of its descriptors: left as it was, never waited on)."""
    try:
        fd = int(fd_text)
        if not stat.S_ISFIFO(os.fstat(fd).st_mode):
            return ""
        blocking = os.get_blocking(fd)
    except (ValueError, OSError):
        return ""
    os.set_blocking(fd, False)  # the launcher's pipe holds the secret, its write end closed: no wait
    chunks = []
    try:
        while chunk := os.read(fd, 4096):
            chunks.append(chunk)
    except OSError:  # BlockingIOError: a pipe of something else, still open for writing
        os.set_blocking(fd, blocking)
        return ""
    os.close(fd)
    return b"".join(chunks).decode(errors="replace")
