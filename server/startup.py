"""Process start-up of a server: logging, memory tuning and the python-socketio version check."""
from __future__ import annotations

import logging

from .compat import check_socketio_versions

log = logging.getLogger("server")


def setup_logging(verbose: bool) -> None:
    """INFO (``--verbose``: DEBUG) on stderr; the Socket.IO and web server loggers quieter."""
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    for noisy in ("socketio", "engineio", "eventlet.wsgi"):
        logging.getLogger(noisy).setLevel(logging.INFO if verbose else logging.WARNING)


def tune_malloc() -> bool:
    """Stop glibc from returning freed frame-sized arrays to the OS every frame.

    Each camera frame allocates and frees arrays of a few hundred kB. With
    glibc's defaults they are unmapped (or trimmed off the heap) on free and
    page-faulted back in on the next frame, which makes the perception step
    about 3x slower. Raising the mmap and trim thresholds keeps that memory
    in the process (a few MB). Call once at program start; a no-op (False)
    where glibc's ``mallopt`` is not available.
    """
    import ctypes
    import ctypes.util

    M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, 32 << 20)) and bool(mallopt(M_TRIM_THRESHOLD, 128 << 20))


def start_up(verbose: bool) -> int | None:
    """Logging, memory tuning and the python-socketio version check; an exit code on failure."""
    setup_logging(verbose)
    tune_malloc()
    problem = check_socketio_versions()
    if problem:
        log.error("cannot serve the simulator: %s", problem)
        return 2
    return None
