"""A live view of the rover in the browser: camera, vision image, world map and figures.

``python rover_drive.py --view`` (with Unity, or with ``--sim``) serves the page on
loopback and logs its URL. Everything the page needs is served from this package (no CDN),
and the page only ever reads what the autopilot already computed, so a slow browser, or
none, never slows the autopilot.
"""
from .server import LiveView

__all__ = ["LiveView"]
