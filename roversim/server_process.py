"""``ServerProcess``: start a solution's autopilot server (any command), wait until it listens,
stop it and every process it started, and tell what it said on the way.

The grader (``roversim.grade``) runs a solution unchanged, as the Unity simulator would meet it:
``python drive_rover.py`` in its ``code/`` folder. The command runs in a process group of its
own, so that stopping it (SIGTERM to the group, SIGKILL after a grace period) also stops the
processes it started. Its stdout and stderr go to files (a solution printing every frame must
not block on a full pipe); their last lines and the last Python traceback of stderr are what a
grade shows when the server fails.
"""
from __future__ import annotations

import logging
import os
import shlex
import signal
import socket
import subprocess
import time
from pathlib import Path
from typing import Sequence

logger = logging.getLogger(__name__)

__all__ = ["ServerProcess", "ServerFailed", "port_is_open", "last_traceback", "tail"]

#: Lines of a log a failure message quotes.
TAIL_LINES = 12


class ServerFailed(RuntimeError):
    """The server could not be started, exited before it listened, or never listened.

    ``str()`` is the whole message (with the server's stderr tail); ``summary`` one line of it
    (what happened, and the exception of its last traceback when there is one)."""

    def __init__(self, message: str, summary: str | None = None) -> None:
        super().__init__(message)
        self.summary = summary or message.splitlines()[0]


def port_is_open(host: str, port: int, timeout: float = 0.2) -> bool:
    """Whether something accepts TCP connections on ``host:port`` now."""
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def tail(path: Path, lines: int = TAIL_LINES) -> list[str]:
    """The last ``lines`` non-empty lines of a text file (empty when it is missing)."""
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 64 * 1024))
            text = f.read().decode("utf-8", "replace")
    except OSError:
        return []
    return [line.rstrip() for line in text.splitlines() if line.strip()][-lines:]


def last_traceback(path: Path, lines: int = TAIL_LINES) -> tuple[int, list[str]]:
    """(how many Python tracebacks the file holds, the last lines of the last one: the frames
    nearest the error and the error itself)."""
    try:
        text = Path(path).read_text("utf-8", "replace")
    except OSError:
        return 0, []
    marker = "Traceback (most recent call last):"
    count = text.count(marker)
    if not count:
        return 0, []
    block = text[text.rindex(marker):].splitlines()
    # The traceback runs while its lines are indented frames; the first unindented line after
    # the header is the exception itself.
    end = len(block)
    for i, line in enumerate(block[1:], start=1):
        if line and not line[0].isspace():
            end = i + 1
            break
    return count, [line.rstrip() for line in block[:end] if line.strip()][-lines:]


class ServerProcess:
    """One run of a server command.

    Args:
        command: the command line (split as a POSIX shell would, without running a shell);
            ``{port}`` in it is replaced by ``port``.
        cwd: the folder to run it in (a solution's ``code/``: the starter reads
            ``../calibration_images/map_bw.png`` from there).
        port: where it is expected to listen, on ``host``.
        log_dir: where ``server_stdout.log`` and ``server_stderr.log`` go.
        env: extra environment variables; ``python_path`` folders are put first on its
            ``PYTHONPATH``.
    """

    def __init__(self, command: str, cwd: Path | None, port: int, log_dir: Path,
                 host: str = "127.0.0.1", env: dict[str, str] | None = None,
                 python_path: Sequence[Path] = ()) -> None:
        self.argv = shlex.split(command.replace("{port}", str(port)))
        if not self.argv:
            raise ServerFailed("--server is empty")
        self.command = command
        self.cwd = Path(cwd) if cwd is not None else None
        self.host = host
        self.port = port
        self.log_dir = Path(log_dir)
        self.stdout_path = self.log_dir / "server_stdout.log"
        self.stderr_path = self.log_dir / "server_stderr.log"
        self.env = dict(os.environ)
        self.env.update(env or {})
        self.env["PYTHONUNBUFFERED"] = "1"  # the stderr tail is complete when it dies
        if python_path:
            parts = [str(Path(p).resolve()) for p in python_path]
            if self.env.get("PYTHONPATH"):
                parts.append(self.env["PYTHONPATH"])
            self.env["PYTHONPATH"] = os.pathsep.join(parts)
        self.process: subprocess.Popen | None = None
        self.started_at: float | None = None
        self.ready_after: float | None = None  # s from start to listening
        self.stopped = False  # stopped by stop() (else, once exited, it exited on its own)

    # ------------------------------------------------------------------ life cycle
    def start(self, timeout: float = 60.0) -> None:
        """Start the command and wait until ``host:port`` accepts connections.

        Raises ServerFailed, with the reason and the tail of its stderr, when the port is
        already taken, the command cannot start, it exits first, or ``timeout`` s of wall time
        pass; it is stopped then."""
        if port_is_open(self.host, self.port):
            raise ServerFailed(
                f"port {self.port} is already in use: another server is listening there, and the "
                "simulator would drive it instead; stop it, or run the solution on another "
                "--port")
        if self.cwd is not None and not self.cwd.is_dir():
            raise ServerFailed(f"--cwd {self.cwd} is not a folder")
        self.log_dir.mkdir(parents=True, exist_ok=True)
        with open(self.stdout_path, "wb") as out, open(self.stderr_path, "wb") as err:
            try:
                self.process = subprocess.Popen(self.argv, cwd=self.cwd, env=self.env,
                                                stdin=subprocess.DEVNULL, stdout=out, stderr=err,
                                                start_new_session=True)
            except OSError as exc:
                raise ServerFailed(f"cannot start {self.command!r}: {exc}") from exc
        self.started_at = time.monotonic()
        logger.info("started %r (pid %d) in %s", self.command, self.process.pid, self.cwd or ".")
        deadline = self.started_at + timeout
        while True:
            code = self.process.poll()
            if code is not None:
                raise self.failure(f"exited with code {code} before it listened on port {self.port}")
            if port_is_open(self.host, self.port):
                self.ready_after = time.monotonic() - self.started_at
                logger.info("server listening on %s:%d after %.1f s", self.host, self.port,
                            self.ready_after)
                return
            if time.monotonic() > deadline:
                self.stop()
                raise self.failure(
                    f"did not listen on port {self.port} within {timeout:g} s (stopped); "
                    "does it listen on another port? (the starter's drive_rover.py listens on 4567)")
            time.sleep(0.1)

    @property
    def exit_code(self) -> int | None:
        """The exit code once it has exited on its own or been stopped, else None."""
        return None if self.process is None else self.process.poll()

    def stop(self, grace: float = 5.0) -> int | None:
        """SIGTERM to its process group, SIGKILL after ``grace`` s; returns the exit code
        (None if it never started). Idempotent."""
        proc = self.process
        if proc is None:
            return None
        if proc.poll() is None:
            self.stopped = True
        for sig, wait in ((signal.SIGTERM, grace), (signal.SIGKILL, 5.0)):
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                break  # the whole group is gone
            except PermissionError:  # pragma: no cover - not our group
                proc.send_signal(sig)
            try:
                proc.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                continue
            # the leader is gone: anything it started is signalled once more below
            if sig == signal.SIGTERM:
                _kill_group(proc.pid, signal.SIGKILL)
            break
        return proc.poll()

    # ------------------------------------------------------------------ what it said
    def failure(self, what: str) -> ServerFailed:
        """ServerFailed: ``"the server <what>"`` plus the tail of its stderr; its summary adds
        the exception of the last traceback on its stderr, if any."""
        lines = tail(self.stderr_path)
        text = f"the server {what!s}"
        summary = text
        _, trace = last_traceback(self.stderr_path)
        if trace:
            summary += f": {trace[-1].strip()}"
        if lines:
            text += "; its stderr ends with:\n    " + "\n    ".join(lines)
        else:
            text += " (nothing on its stderr)"
        return ServerFailed(text, summary)

    def facts(self) -> dict:
        """JSON-ready: command, folder, pid, exit code, the stderr tail and the last traceback."""
        count, trace = last_traceback(self.stderr_path)
        return {
            "command": self.command,
            "cwd": str(self.cwd) if self.cwd is not None else None,
            "port": self.port,
            "pid": self.process.pid if self.process is not None else None,
            "ready_after_s": round(self.ready_after, 2) if self.ready_after is not None else None,
            "exit_code": self.exit_code,
            "died": self.exit_code is not None and not self.stopped,
            "stderr_tail": tail(self.stderr_path),
            "tracebacks": count,
            "last_traceback": trace,
            "stdout_log": self.stdout_path.name,
            "stderr_log": self.stderr_path.name,
        }


def _kill_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass
