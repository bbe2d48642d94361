"""One mission of a sweep, in whatever process runs it, and the files that travel with it.

``run_one(index, argv)`` runs the mission of ``python rover_drive.py --sim`` given by ``argv``
and returns its report; ``python -m mission.sweep`` calls it in a process of its own
(``--backend local``) or in a Ray task (``--backend ray``, ``mission.ray_backend``).

A Ray task may run on another machine, where the sweep's paths mean nothing: ``pack`` takes the
files a command line names (``--world``, ``--spawn-points``, an ``--autopilot path/file.py:Class``)
out of it and keeps their contents, and ``unpack`` writes them into a folder of the worker and
puts their new paths back. Only the project itself (and its requirements) must be there.
"""
from __future__ import annotations

import contextlib
import io
import logging
import socket
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]

#: Options whose value is a file the worker needs.
FILE_OPTIONS = ("--world", "--spawn-points")

_progress_queue: Any = None  # in a local worker process: where its mission's progress goes


def init_worker(queue: Any) -> None:
    """A local worker process's initializer: the sweep's progress queue."""
    global _progress_queue
    _progress_queue = queue


def use_one_core() -> None:
    """A sweep runs one mission per core: OpenCV on one thread (its own worker threads would
    only compete with the other missions for the cores; the results are the same)."""
    import cv2

    cv2.setNumThreads(1)


def run_one(index: int, argv: list[str], queue: Any = None) -> dict:
    """One mission, as ``python rover_drive.py --sim`` runs it (``argv``); returns its report.

    Progress goes to ``queue`` (default: the local worker's, ``init_worker``) as ``(index,
    sim_time)``, once a simulated second; the mission's own output is discarded (kept for the
    error message of a failed run). The report gets ``run_wall_time``, and ``host`` and
    ``project`` (the folder of the project that ran it)."""
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    from mission import run as mission_run

    use_one_core()

    queue = _progress_queue if queue is None else queue
    listener = None
    if queue is not None:
        def listener(progress: dict) -> None:
            if "sim_time" in progress:
                queue.put((index, float(progress["sim_time"])))

        mission_run.progress_listeners.append(listener)
    sink = io.StringIO()
    started = time.monotonic()
    try:
        with tempfile.TemporaryDirectory() as tmp, \
                contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
            args = mission_run.build_parser().parse_args([*argv, "--snapshots", tmp])
            problem = mission_run.start_up(False)
            if problem is not None:
                raise RuntimeError(f"cannot start the server (exit code {problem})")
            mission_run.quiet_autopilot_logs()
            logging.getLogger().setLevel(logging.WARNING)
            try:
                report = (mission_run.run_mission_inprocess(args) if args.in_process
                          else mission_run.run_mission(args))
            except Exception as exc:
                raise RuntimeError(f"{type(exc).__name__}: {exc}\n{sink.getvalue()[-2000:]}") from exc
    finally:  # a worker that runs another mission next must not report this one's progress
        if listener is not None:
            mission_run.progress_listeners.remove(listener)
    report["run_wall_time"] = round(time.monotonic() - started, 2)
    report["host"], report["project"] = socket.gethostname(), str(REPO)  # where it ran
    return report


# --------------------------------------------------------------------------- #
# Files that travel with a task
# --------------------------------------------------------------------------- #
@dataclass
class Packed:
    """A mission's command line with its files taken out: ``argv`` names each by the key of
    its contents in ``files`` (a plain file name); ``autopilot`` is the ``--autopilot file.py:Class``
    as given, for the report."""

    argv: list[str]
    files: dict[str, bytes] = field(default_factory=dict)
    autopilot: str | None = None


def pack(argv: list[str]) -> Packed:
    """``argv`` with the files it names (``FILE_OPTIONS``, an ``--autopilot file.py:Class``)
    replaced by names of their contents (``world.png``, ``spawn-points.json``, the autopilot's
    own file name, so that its module keeps its name)."""
    packed = Packed(list(argv))
    for i, option in enumerate(argv[:-1]):
        value = argv[i + 1]
        if option in FILE_OPTIONS:
            name = f"{option.lstrip('-')}{Path(value).suffix}"
            packed.files[name] = Path(value).read_bytes()
            packed.argv[i + 1] = name
        elif option == "--autopilot":
            module, sep, cls = value.rpartition(":")
            if sep and (module.endswith(".py") or "/" in module or module.startswith(".")):
                # a file, as the registry reads it
                name = Path(module).name
                packed.files[name] = Path(module).read_bytes()
                packed.argv[i + 1] = f"{name}:{cls}"
                packed.autopilot = value
    return packed


def unpack(packed: Packed, folder: Path) -> list[str]:
    """Write ``packed``'s files into ``folder``; its command line with their paths there."""
    argv = list(packed.argv)
    for name, content in packed.files.items():
        (folder / name).write_bytes(content)
    for i, option in enumerate(argv[:-1]):
        value = argv[i + 1]
        if option in FILE_OPTIONS and value in packed.files:
            argv[i + 1] = str(folder / value)
        elif option == "--autopilot" and value.rpartition(":")[0] in packed.files:
            argv[i + 1] = str(folder / value)
    return argv
