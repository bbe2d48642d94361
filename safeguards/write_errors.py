"""Failing writes (snapshots, recorded frames) logged once per kind of failure.

A full disk or an unwritable folder must not flood the log with one error
per frame or per snapshot, nor stop the driving: the first failure of each
kind (``ENOSPC``, ``EACCES``, ``ENOTDIR``, ...) is logged as an ERROR, later
ones at DEBUG, and the first write that succeeds again is logged once.
"""
from __future__ import annotations

import errno
import logging

log = logging.getLogger("server")


def failure_kind(exc: BaseException) -> str:
    """``ENOSPC``, ``EACCES``, ... for an OSError, else the exception's type name."""
    code = getattr(exc, "errno", None)
    return errno.errorcode.get(code, type(exc).__name__) if code else type(exc).__name__


class WriteErrors:
    """Bookkeeping of one kind of write (``what``: "snapshot", "camera frame")."""

    def __init__(self, what: str) -> None:
        self.what = what
        self.kinds: dict[str, int] = {}  # kind -> failures
        self.failing = False

    @property
    def failures(self) -> int:
        return sum(self.kinds.values())

    def failed(self, exc: BaseException, where: object) -> None:
        kind = failure_kind(exc)
        first = kind not in self.kinds
        self.kinds[kind] = self.kinds.get(kind, 0) + 1
        self.failing = True
        if first:
            log.error("cannot write the %s to %s: %s [%s; logged once per kind of failure, "
                      "driving goes on, writes are retried]", self.what, where, exc, kind)
        else:
            log.debug("cannot write the %s to %s: %s", self.what, where, exc)

    def succeeded(self, where: object) -> None:
        if self.failing:
            self.failing = False
            log.info("the %s was written to %s again (%d failed writes before)", self.what,
                     where, self.failures)
