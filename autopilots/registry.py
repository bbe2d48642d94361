"""Find an autopilot by name or by import path: what every ``--autopilot`` option takes.

* A registered name: ``report`` (the default, the report's faithful autopilot) or ``explorer``.
* ``package.module:Class``: any importable class (the project root and the current folder are
  on ``sys.path``), e.g. ``--autopilot examples.wall_follower:WallFollower``.
* ``path/to/file.py:Class``: a class in a file, imported under the file's stem.

The class must have the protocol's ``create``, ``step`` and ``summary`` (``autopilots.base``);
subclassing ``autopilots.RoverAutopilot`` gives all of them.
"""
from __future__ import annotations

import importlib
import importlib.util
import inspect
import logging
import sys
from pathlib import Path
from typing import Any

log = logging.getLogger("autopilots")

#: Registered names -> "module:Class".
AUTOPILOTS = {"report": "autopilots.report:ReportAutopilot",
              "explorer": "explorer.autopilot:ExplorerAutopilot"}
DEFAULT_AUTOPILOT = "report"
REQUIRED = ("create", "step", "summary")

AUTOPILOT_HELP = ("which autopilot drives: 'report' (default), the report's faithful perception and "
                  "decision; 'explorer', mapping with an evidence grid, frontier planning, sample "
                  "collection and return home; or your own, as module:Class (e.g. "
                  "mypkg.mymodule:MyAutopilot) or path/to/file.py:Class (README, 'Your own "
                  "autopilot')")


def _load_module(module: str) -> Any:
    if module.endswith(".py") or "/" in module or module.startswith("."):
        path = Path(module)
        if not path.is_file():
            raise ValueError(f"autopilot file {module} not found")
        name = path.stem
        spec = importlib.util.spec_from_file_location(name, path)
        if spec is None or spec.loader is None:
            raise ValueError(f"cannot import {module}")
        loaded = importlib.util.module_from_spec(spec)
        sys.modules.setdefault(name, loaded)
        spec.loader.exec_module(loaded)
        return loaded
    if "" not in sys.path and str(Path.cwd()) not in sys.path:  # the user's own folder
        sys.path.append(str(Path.cwd()))
    return importlib.import_module(module)


def autopilot_class(spec: str = DEFAULT_AUTOPILOT) -> type:
    """The autopilot class named by ``spec`` (a registered name, ``module:Class`` or
    ``file.py:Class``). Raises ValueError with the reason when it cannot be found or used."""
    target = AUTOPILOTS.get(spec, spec)
    module, sep, name = target.rpartition(":")
    if not sep or not module or not name:
        raise ValueError(f"unknown autopilot {spec!r}: give one of {', '.join(AUTOPILOTS)}, "
                         "or module:Class, or path/to/file.py:Class")
    try:
        loaded = _load_module(module)
    except ImportError as exc:
        raise ValueError(f"cannot import the autopilot module {module!r}: {exc}") from exc
    cls = loaded
    for part in name.split("."):
        cls = getattr(cls, part, None)
        if cls is None:
            raise ValueError(f"{module!r} has no {name!r} (autopilot {spec!r})")
    if not inspect.isclass(cls):
        raise ValueError(f"autopilot {spec!r} is not a class")
    missing = [m for m in REQUIRED if not callable(getattr(cls, m, None))]
    if missing:
        raise ValueError(f"autopilot {spec!r} lacks {', '.join(missing)}: an autopilot has "
                         "create(ground_truth, name=..., **options), step(data, now=None) and "
                         "summary() (subclass autopilots.RoverAutopilot to get them)")
    return cls


def autopilot_options(cls: type, fps: float | None = None, time_budget: float | None = None,
                      home_by: float | None = None) -> dict[str, float]:
    """The keyword options for ``cls.create`` from the command line: those the class names in
    its ``OPTIONS`` (``fps``, ``time_budget``, ``home_by``). A ``time_budget`` or ``home_by``
    the class does not take is logged and left out."""
    accepted = tuple(getattr(cls, "OPTIONS", ()))
    options: dict[str, float] = {}
    if fps is not None and "fps" in accepted:
        options["fps"] = float(fps)
    for key, value, what in (("time_budget", time_budget, "time budget"),
                             ("home_by", home_by, "deadline")):
        if value is None:
            continue
        if key in accepted:
            options[key] = float(value)
        else:
            log.warning("--%s ignored: autopilot %s takes no %s", key.replace("_", "-"),
                        cls.__name__, what)
    return options


def create_autopilot(spec: str, ground_truth: Any, name: str = "rover", fps: float | None = None,
                     time_budget: float | None = None, home_by: float | None = None,
                     **extra: Any) -> Any:
    """``autopilot_class(spec).create(ground_truth, name=name, **options)`` with the options
    it takes (``autopilot_options``) and any ``extra`` keyword options."""
    cls = autopilot_class(spec)
    return cls.create(ground_truth, name=name, **autopilot_options(cls, fps, time_budget, home_by),
                      **extra)
