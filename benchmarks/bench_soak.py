"""Soak: an hour-long headless mission, the server's and the simulator's memory sampled.

Run on purpose (not a test): ``python benchmarks/bench_soak.py`` (3600 simulated
seconds; 10-30 min of wall time depending on the machine). ``--duration 120``
is the scaled version that tests/test_soak.py runs.

``rover_drive.py`` (with periodic snapshots, as a user would run it) and
``python -m roversim`` run as two processes over loopback, exactly as with
Unity. Every simulated minute (scaled: every ``duration / 60``) the RSS of
both is read from ``/proc/PID/status``. Targets (issue #8):

* flat RSS after warm-up (the first sixth of the run): growth <= 20 MB per
  hour, scaled to the duration but never below ``RSS_FLOOR_MB`` (the
  allocator's own jitter, which does not scale down);
* zero bad frames (the server's summary and its log);
* a bounded log: INFO lines at most once per wall-clock second on average,
  besides a handful of start-up and connection lines; no WARNING, ERROR or
  traceback.

Prints a table and a JSON result; exit status 1 if a target is missed.
"""
from __future__ import annotations

import argparse
import json
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

HOUR = 3600.0
GROWTH_MB_PER_HOUR = 20.0
RSS_FLOOR_MB = 1.0  # below this, growth over a short run is allocator noise
WARMUP_SHARE = 1 / 6
FIXED_INFO_LINES = 12  # listening, scoring, connects/disconnects, signal, stopped


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rss_mb(pid: int) -> float:
    """Resident set size of a process in MB (0 if it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def _wait_listening(port: int, proc: subprocess.Popen, log: Path, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return
        except OSError:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("server did not start:\n" + log.read_text())
            time.sleep(0.1)


def run_soak(duration: float = HOUR, out_dir: Path | None = None, seed: int = 0,
             fps: float = 30.0, snapshot_every: float = 10.0) -> dict:
    """Run the soak; returns samples, figures and the verdict of each target."""
    out = Path(out_dir or tempfile.mkdtemp(prefix="soak-"))
    out.mkdir(parents=True, exist_ok=True)
    port = free_port()
    server_log = out / "server.log"
    sample_every = duration / 60.0  # every simulated minute of an hour, scaled
    t0 = time.monotonic()
    with open(server_log, "w") as log_file:
        server = subprocess.Popen(
            [sys.executable, str(REPO / "rover_drive.py"), "--port", str(port),
             "--snapshots", str(out / "snaps"), "--snapshot-every", str(snapshot_every)],
            cwd=out, stdout=log_file, stderr=subprocess.STDOUT)
        try:
            _wait_listening(port, server, server_log)
            sim = subprocess.Popen(
                [sys.executable, "-m", "roversim", "--port", str(port), "--duration", str(duration),
                 "--seed", str(seed), "--fps", str(fps), "--progress"],
                cwd=REPO, stdout=subprocess.PIPE, stderr=open(out / "sim.log", "w"), text=True)
            samples, report_lines, next_sample = [], [], 0.0
            for line in sim.stdout:
                progress = None
                if line.startswith("{") and line.rstrip().endswith("}"):
                    try:
                        progress = json.loads(line)
                    except ValueError:
                        progress = None
                if progress is None or "sim_time" not in progress:
                    report_lines.append(line)
                    continue
                if progress["sim_time"] + 1e-6 >= next_sample:
                    samples.append({"sim_time": progress["sim_time"],
                                    "wall": round(time.monotonic() - t0, 1),
                                    "server_mb": round(rss_mb(server.pid), 2),
                                    "sim_mb": round(rss_mb(sim.pid), 2)})
                    next_sample += sample_every
            sim_code = sim.wait()
        finally:
            if server.poll() is None:
                server.send_signal(signal.SIGTERM)
                try:
                    server.wait(60)
                except subprocess.TimeoutExpired:
                    server.kill()
    wall = time.monotonic() - t0
    try:
        report = json.loads("".join(report_lines))
    except ValueError:
        report = {"raw": "".join(report_lines)[-2000:]}
    return evaluate(samples, server_log.read_text(), report, duration, wall, sim_code, out)


def evaluate(samples: list[dict], log: str, report: dict, duration: float, wall: float,
             sim_code: int, out: Path) -> dict:
    warm = [s for s in samples if s["sim_time"] >= WARMUP_SHARE * duration]
    allowed = max(GROWTH_MB_PER_HOUR * duration / HOUR, RSS_FLOOR_MB)
    growth = {key: round(max(s[key] for s in warm) - warm[0][key], 2)
              for key in ("server_mb", "sim_mb")} if warm else {}
    summaries = re.findall(r"disconnected after (\d+) frames \((\d+) bad\)", log)
    frames, bad = (int(summaries[-1][0]), int(summaries[-1][1])) if summaries else (0, -1)
    levels = re.findall(r"^\S+ \S+ (DEBUG|INFO|WARNING|ERROR|CRITICAL) ", log, re.M)
    info = levels.count("INFO")
    problems = [line for line in log.splitlines()
                if re.match(r"^\S+ \S+ (WARNING|ERROR|CRITICAL) ", line) or "Traceback" in line]
    info_per_s = info / wall if wall else 0.0
    checks = {
        "simulator completed": sim_code == 0 and bool(report.get("completed")),
        f"server RSS growth <= {allowed:.1f} MB": bool(growth) and growth["server_mb"] <= allowed,
        f"simulator RSS growth <= {allowed:.1f} MB": bool(growth) and growth["sim_mb"] <= allowed,
        "zero bad frames": bad == 0 and "bad telemetry" not in log and "undecodable" not in log,
        "INFO at most once per second": info <= wall + FIXED_INFO_LINES,
        "no warnings, errors or tracebacks": not problems,
    }
    return {"duration": duration, "wall_seconds": round(wall, 1), "samples": samples,
            "rss_growth_after_warmup_mb": growth, "rss_growth_allowed_mb": allowed,
            "frames": frames, "bad_frames": bad, "info_lines": info,
            "info_lines_per_second": round(info_per_s, 3), "log_bytes": len(log.encode()),
            "log_problems": problems[:10], "report": {k: report.get(k) for k in (
                "completed", "sim_time", "frames", "mapped_percent", "fidelity_percent",
                "samples_collected", "stop_reason") if k in report},
            "checks": checks, "ok": all(checks.values()), "out": str(out)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=HOUR,
                        help="simulated seconds (default: %(default)s; 120 is the test's version)")
    parser.add_argument("--seed", type=int, default=0, help="mission seed (default: %(default)s)")
    parser.add_argument("--out", type=Path, default=None,
                        help="folder for the logs and snapshots (default: a temporary one)")
    parser.add_argument("--json", type=Path, default=None, help="also write the result here")
    args = parser.parse_args(argv)
    result = run_soak(args.duration, args.out, seed=args.seed)
    print(f"soak: {args.duration:.0f} simulated s in {result['wall_seconds']:.0f} wall s, "
          f"{result['frames']} frames, {result['bad_frames']} bad", file=sys.stderr)
    print(f"{'sim s':>8} {'wall s':>8} {'server MB':>10} {'sim MB':>8}", file=sys.stderr)
    for s in result["samples"]:
        print(f"{s['sim_time']:8.0f} {s['wall']:8.1f} {s['server_mb']:10.1f} {s['sim_mb']:8.1f}",
              file=sys.stderr)
    print(f"RSS growth after warm-up: {result['rss_growth_after_warmup_mb']} "
          f"(allowed {result['rss_growth_allowed_mb']:.1f} MB); INFO lines "
          f"{result['info_lines']} = {result['info_lines_per_second']}/s; log "
          f"{result['log_bytes']} bytes", file=sys.stderr)
    for name, passed in result["checks"].items():
        print(f"  [{'ok' if passed else 'FAIL'}] {name}", file=sys.stderr)
    text = json.dumps(result, indent=2)
    if args.json:
        args.json.write_text(text + "\n")
    print(text)
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
