"""``python -m mission.sweep --backend ray``: each mission one Ray task, here or on a cluster.

Ray is optional (``pip install -r requirements-ray.txt``); this module is imported only for
``--backend ray``. Each mission is one task with ``num_cpus=1``: ``mission.task.run_one`` of
its command line, with the files it names sent along as contents (``mission.task.pack``), so a
worker on another machine needs only the project. A task whose worker dies is run again once
(``max_retries=1``); a mission that raises is not (it would raise again) and comes back as its
exception. The missions' progress comes back through an actor (``ProgressQueue``), to the same
progress bar as the local backend's.

Without an address, a local Ray is started for the sweep with ``--jobs`` CPUs (no dashboard)
and its workers run this checkout in place. With ``address`` ("auto": the cluster ``ray start``
runs on this machine, or ``HOST:PORT``) the sweep joins that cluster, and the project is sent
to it as the job's ``working_dir`` (without what ``.gitignore`` and ``SHIP_EXCLUDES`` leave
out).
"""
from __future__ import annotations

import logging
import os
import queue as queue_module
import tempfile
import time
from pathlib import Path
from typing import Any, Iterator, Sequence

import ray

from .task import REPO, Packed, pack, run_one, unpack

log = logging.getLogger("mission.sweep")

#: Not sent to a cluster with the project: what no mission reads.
SHIP_EXCLUDES = [".git", "tests", "docs", "runs", "test-artifacts", "out"]


@ray.remote(num_cpus=0)
class _Inbox:
    """The missions' progress lines, kept until the sweep takes them."""

    def __init__(self) -> None:
        self.items: list = []

    def put(self, item: Any) -> None:
        self.items.append(item)

    def take(self) -> list:
        items, self.items = self.items, []
        return items


class ProgressQueue:
    """The missions' progress, as ``run_one`` and the sweep's progress bar use a queue.

    ``put`` (in a task) never waits: a task blocked in ``ray.get`` gives its CPU back to Ray,
    which would start another mission on it, more at once than the sweep's CPUs. ``get`` (in
    the sweep) raises ``queue.Empty`` after ``timeout`` seconds without a line, like a queue's.
    """

    def __init__(self) -> None:
        self.inbox = _Inbox.remote()
        self._buffer: list = []

    def put(self, item: Any) -> None:
        self.inbox.put.remote(item)

    def get(self, timeout: float = 0.1) -> Any:
        if not self._buffer:
            self._buffer = ray.get(self.inbox.take.remote())
        if not self._buffer:
            time.sleep(timeout)
            raise queue_module.Empty
        return self._buffer.pop(0)


@ray.remote(num_cpus=1, max_retries=1)
def mission_task(index: int, packed: Packed, queue: Any) -> dict:
    """One mission on a Ray worker: its files written into a folder of its own, then run."""
    with tempfile.TemporaryDirectory(prefix="rover-mission-") as folder:
        report = run_one(index, unpack(packed, Path(folder)), queue)
    if packed.autopilot is not None:  # the autopilot file as the sweep named it, not the copy
        report["autopilot"] = packed.autopilot
    return report


class RayBackend:
    """Runs a sweep's missions as Ray tasks (``with RayBackend(...) as backend``)."""

    name = "ray"

    def __init__(self, jobs: int, address: str | None = None, ship_project: bool | None = None,
                 verbose: bool = False) -> None:
        self.jobs = jobs
        self.address = address
        # The project goes to the workers as the job's working_dir: by default on a cluster
        self.ship_project = address is not None if ship_project is None else ship_project
        self.verbose = verbose
        self.queue: Any = None
        self.cpus = 0

    def runtime_env(self) -> dict:
        """What every worker gets: the project (shipped, or this checkout on the path)."""
        if self.ship_project:
            return {"working_dir": str(REPO), "excludes": SHIP_EXCLUDES}
        path = [str(REPO), os.getcwd(), *filter(None, [os.environ.get("PYTHONPATH")])]
        return {"env_vars": {"PYTHONPATH": os.pathsep.join(path)}}

    def __enter__(self) -> "RayBackend":
        # No FutureWarning about accelerator variables at start-up: this sweep uses none.
        os.environ.setdefault("RAY_ACCEL_ENV_VAR_OVERRIDE_ON_ZERO", "0")
        options: dict[str, Any] = {
            "runtime_env": self.runtime_env(), "log_to_driver": self.verbose,
            "logging_level": logging.INFO if self.verbose else logging.WARNING}
        if self.address is None:  # a Ray of our own, even if 'ray start' runs one here
            options.update(address="local", num_cpus=self.jobs, include_dashboard=False)
        else:
            options["address"] = self.address
        context = ray.init(**options)
        self.cpus = int(ray.cluster_resources().get("CPU", 0))
        log.info("Ray %s: %d CPUs (%s)", ray.__version__, self.cpus,
                 getattr(context, "address_info", {}).get("address", self.address or "local"))
        self.queue = ProgressQueue()
        return self

    def __exit__(self, *exc: Any) -> None:
        ray.shutdown()  # stops the Ray this sweep started; leaves a cluster it joined running

    def results(self, runs: Sequence[Any]) -> Iterator[tuple[Any, dict | BaseException]]:
        """Submit every run (``.index``, ``.argv``); yield ``(run, report or exception)`` as
        each finishes."""
        pending = {mission_task.remote(run.index, pack(run.argv), self.queue): run for run in runs}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                run = pending.pop(ref)
                try:
                    yield run, ray.get(ref)
                except ray.exceptions.RayTaskError as exc:  # the mission raised: its own error
                    cause = getattr(exc, "cause", None)
                    yield run, cause if isinstance(cause, BaseException) else exc
                except ray.exceptions.RayError as exc:  # the worker died again, ...
                    yield run, exc
