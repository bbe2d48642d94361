"""A live view of the rover in the browser: camera, vision image, world map and figures.

``python rover_drive.py --view`` (with Unity, or with ``--sim``) serves the page on
loopback and logs its URL. Everything the page needs is served from this package (no CDN),
and the page only ever reads what the autopilot already computed, so a slow browser, or
none, never slows the autopilot.
"""
from .server import LiveView

__all__ = ["LiveView", "start_view"]


def start_view(server, port: int) -> LiveView:
    """Serve the live browser view of ``server`` (a ``server.RoverServer``) on
    127.0.0.1:``port`` (0 = any free port); returns the started ``LiveView``."""
    view = LiveView(server, port=port)
    view.start()
    return view
