"""World-map snapshots: ``map.png``, ``worldmap.npy`` and ``stats.json``, each written atomically."""
from __future__ import annotations

import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from supporting_functions import map_view


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _atomic_write(path: Path, write) -> None:
    """Write via a temporary file in the same folder, then rename over ``path``.

    The file gets the mode a plain ``open()`` would give (0666 minus the
    umask), not the temporary file's 0600.
    """
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def save_snapshot(autopilot: Any, directory: Path, prefix: str = "") -> Path:
    """Write ``<prefix>map.png`` (the map view), ``<prefix>worldmap.npy`` (raw
    float32 world map, [y, x, (obstacle, rock, navigable)]) and
    ``<prefix>stats.json`` (its ``summary()``), each atomically. Returns the PNG path.

    The map files need the autopilot's ``rover`` (``supporting_functions.RoverState``, its
    ``worldmap`` in the starter's format), as every ``autopilots.RoverAutopilot`` has; a plug-in
    without one gets ``stats.json`` alone, and its path is returned."""
    import cv2

    directory.mkdir(parents=True, exist_ok=True)
    summary = json.dumps(autopilot.summary(), indent=2).encode()
    if getattr(autopilot, "rover", None) is None:
        _atomic_write(directory / f"{prefix}stats.json", lambda f: f.write(summary))
        return directory / f"{prefix}stats.json"
    view = map_view(autopilot.rover)
    ok, png = cv2.imencode(".png", cv2.cvtColor(view, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    png_path = directory / f"{prefix}map.png"
    _atomic_write(png_path, lambda f: f.write(png.tobytes()))
    # Saved to memory first: np.save straight to a file reports a full disk as an
    # OSError without errno ("... requested and ... written"), not as ENOSPC.
    npy = io.BytesIO()
    np.save(npy, autopilot.rover.worldmap)
    _atomic_write(directory / f"{prefix}worldmap.npy", lambda f: f.write(npy.getbuffer()))
    _atomic_write(directory / f"{prefix}stats.json", lambda f: f.write(summary))
    return png_path
