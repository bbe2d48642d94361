"""``LiveView``: a small Flask app, on its own loopback socket, showing a ``RoverServer`` live.

The autopilot server calls ``LiveView.on_step`` after every answered telemetry (its
``on_step`` observer). That call only keeps references to what the autopilot already has
(the camera JPEG as received, the encoded vision inset, the rover state) and appends the
pose to the track once per distinct frame: O(1), no encoding. The page polls
``/api/state`` a few times per second and loads ``/api/camera.jpg``, ``/api/vision.jpg``
and ``/api/map.png``; the map PNG is drawn on request, at most once per distinct frame.

Served on its own eventlet WSGI server (a green thread of the autopilot's process): a slow
or vanished browser only ever blocks its own green thread on its own socket.

World frame: x, y in metres (1 map cell = 1 m), yaw in degrees CCW from +x; the map image is
served north up (row 0 = y 199).
"""
from __future__ import annotations

import base64
import json
import logging
import math
import time
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np

log = logging.getLogger("liveview")

STATIC = Path(__file__).resolve().parent / "static"
DEFAULT_PORT = 4568


class LiveView:
    """Live page of the rovers a ``server.RoverServer`` drives.

    Args:
        server: the ``RoverServer`` to watch (its ``on_step`` observer is chained, not replaced).
        host, port: where the page is served (default loopback; port 0 = any free port).
        track_step: metres between two stored points of a rover's track.
        max_track: the most track points kept per rover (older ones are thinned out).
    """

    def __init__(self, server: Any, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                 track_step: float = 0.25, max_track: int = 20000) -> None:
        self.server = server
        self.host, self.port = host, port
        self.track_step = track_step
        self.max_track = max_track
        self.rovers: dict[str, dict[str, Any]] = {}  # autopilot name -> view state
        self.current: str | None = None  # the rover that last drove
        self._previous: Callable | None = server.on_step
        server.on_step = self.on_step
        self._sock = None
        self._thread = None
        self._origin_guard = None
        self.app = self._make_app()

    # ------------------------------------------------------------------ autopilot side
    def on_step(self, autopilot: Any, data: Any, event: str) -> None:
        """Observer of every answered telemetry: keep references, extend the track."""
        if self._previous is not None:
            self._previous(autopilot, data, event)
        rover = getattr(autopilot, "rover", None)  # a plug-in without one is not shown
        if rover is None or rover.pos is None:
            return
        view = self.rovers.get(autopilot.name)
        if view is None or view["autopilot"] is not autopilot:
            view = self.rovers[autopilot.name] = {
                "autopilot": autopilot, "frame": None, "seq": 0, "track": [],
                "fps_t0": time.monotonic(), "fps_n": 0, "fps": 0.0, "map": None}
        self.current = autopilot.name
        frame = autopilot.last_frame
        if frame is view["frame"]:
            return  # the same frame on another chain
        view["frame"] = frame
        view["seq"] += 1
        view["fps_n"] += 1
        now = time.monotonic()  # display only: frames per second shown on the page
        if now - view["fps_t0"] >= 1.0:
            view["fps"] = view["fps_n"] / (now - view["fps_t0"])
            view["fps_t0"], view["fps_n"] = now, 0
        track = view["track"]
        x, y = rover.pos
        if not track or math.hypot(x - track[-1][0], y - track[-1][1]) >= self.track_step:
            track.append((round(x, 2), round(y, 2)))
            if len(track) > self.max_track:
                del track[1::2]  # keep the shape, halve the points

    # ------------------------------------------------------------------ serving
    def start(self) -> str:
        """Listen and serve in a green thread; returns (and logs) the page's URL."""
        import eventlet
        import eventlet.wsgi

        self._sock = eventlet.listen((self.host, self.port))
        self.port = self._sock.getsockname()[1]
        self._thread = eventlet.spawn(eventlet.wsgi.server, self._sock, self._guarded, log_output=False,
                                      log=logging.getLogger("liveview.wsgi"))
        url = f"http://{self.host}:{self.port}/"
        log.warning("live view: %s", url)
        return url

    def stop(self) -> None:
        if self._thread is not None:
            self._thread.kill()
            self._thread = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def _guarded(self, environ: dict, start_response: Callable):
        """The app behind two checks: no cross-origin request (``server_guard.OriginGuard``)
        and a ``Host`` that is an IP address or localhost, so that a web page cannot reach
        the view through a DNS name it rebinds to 127.0.0.1."""
        from safeguards.server_guard import OriginGuard, _literal_or_localhost

        if self._origin_guard is None:
            self._origin_guard = OriginGuard(self.app)
        host = environ.get("HTTP_HOST", "").rsplit(":", 1)[0] if "]" not in \
            environ.get("HTTP_HOST", "") else environ["HTTP_HOST"].split("]")[0] + "]"
        if not _literal_or_localhost(host):
            body = b"the live view answers only to an IP address or localhost\n"
            start_response("403 Forbidden", [("Content-Type", "text/plain"),
                                             ("Content-Length", str(len(body)))])
            return [body]
        return self._origin_guard(environ, start_response)

    def _view(self, name: str | None) -> dict[str, Any] | None:
        return self.rovers.get(name or self.current or "")

    def _make_app(self):
        from flask import Flask, Response, abort, request, send_from_directory

        app = Flask("liveview", static_folder=None)

        @app.get("/")
        def index():
            return send_from_directory(STATIC, "index.html")

        @app.get("/static/<path:name>")
        def static_file(name: str):
            return send_from_directory(STATIC, name)

        @app.get("/api/state")
        def state():
            view = self._view(request.args.get("rover"))
            since = request.args.get("since", default=0, type=int)
            body = self.state(view, since) if view else {"rover": None, "rovers": list(self.rovers)}
            return Response(json.dumps(body), mimetype="application/json",
                            headers={"Cache-Control": "no-store"})

        def image(kind: str):
            view = self._view(request.args.get("rover"))
            if view is None or view["frame"] is None:
                abort(404)
            if kind == "camera":
                body, mime = view["frame"].decoded[2], "image/jpeg"
            elif kind == "vision":
                b64 = view["frame"].vision_b64
                if b64 is None:
                    abort(404)
                body, mime = base64.b64decode(b64), "image/jpeg"
            else:
                body, mime = self.map_png(view), "image/png"
            return Response(body, mimetype=mime, headers={"Cache-Control": "no-store"})

        app.add_url_rule("/api/camera.jpg", "camera", lambda: image("camera"))
        app.add_url_rule("/api/vision.jpg", "vision", lambda: image("vision"))
        app.add_url_rule("/api/map.png", "map", lambda: image("map"))
        return app

    # ------------------------------------------------------------------ content
    def state(self, view: dict[str, Any], since: int = 0) -> dict[str, Any]:
        """The figures, pose, track points from ``since`` on, samples and plan, JSON-ready."""
        autopilot = view["autopilot"]
        rover, stats = autopilot.rover, autopilot.stats
        samples = []
        if rover.samples_pos is not None:
            located = stats.located_mask if stats is not None else ()
            remaining = set()
            tel = autopilot.telemetry
            if tel is not None:
                remaining = {(round(x, 1), round(y, 1)) for x, y in zip(tel.samples_x, tel.samples_y)}
            for i, (sx, sy) in enumerate(zip(*rover.samples_pos)):
                samples.append({"x": float(sx), "y": float(sy),
                                "located": bool(located[i]) if i < len(located) else False,
                                "collected": tel is not None and
                                (round(float(sx), 1), round(float(sy), 1)) not in remaining})
        plan = None
        overlay = getattr(autopilot, "view_overlay", None)
        if callable(overlay):
            plan = overlay()
        track = view["track"]
        since = min(max(since, 0), len(track))
        return {
            "rover": autopilot.name, "rovers": list(self.rovers), "seq": view["seq"],
            "time": round(rover.total_time or 0.0, 2), "telemetries": autopilot.frames,
            # the explorer counts simulated time in frames; the report's only has the wall clock
            "sim_time": (round(float(autopilot.sim_time), 2)
                         if isinstance(getattr(autopilot, "sim_time", None), (int, float)) else None),
            "fps": round(view["fps"], 1),
            "mapped": stats.mapped if stats else 0.0, "fidelity": stats.fidelity if stats else 0.0,
            "located": stats.located if stats else 0, "collected": rover.samples_collected,
            "to_find": rover.samples_to_find, "mode": rover.mode,
            "speed": round(rover.vel or 0.0, 3), "throttle": round(rover.throttle, 3),
            "brake": round(rover.brake, 3), "steer": round(rover.steer, 3),
            "pose": [round(rover.pos[0], 3), round(rover.pos[1], 3), round(rover.yaw, 2)],
            "pitch": round(rover.pitch or 0.0, 2), "roll": round(rover.roll or 0.0, 2),
            "track_start": since, "track": track[since:], "track_len": len(track),
            "samples": samples, "plan": plan, "completed": bool(autopilot.completed),
            "bad_frames": autopilot.bad_frames,
        }

    def map_png(self, view: dict[str, Any]) -> bytes:
        """The world map, north up, 200x200 PNG: navigable blue, obstacle red, rocks yellow,
        the ground truth faint green; drawn at most once per distinct frame."""
        cached = view["map"]
        if cached is not None and cached[0] == view["seq"]:
            return cached[1]
        rover = view["autopilot"].rover
        worldmap = rover.worldmap
        nav = worldmap[:, :, 2] > 0
        obstacle = (worldmap[:, :, 0] > 0) & ~nav
        rgb = np.zeros((200, 200, 3), np.uint8)
        if rover.ground_truth is not None:
            rgb[:, :, 1] = rover.ground_truth[:, :, 1] // 5
        rgb[obstacle] = (200, 40, 40)
        rgb[nav] = (60, 110, 255)
        rgb[worldmap[:, :, 1] > 0] = (255, 220, 0)
        ok, png = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(rgb[::-1]), cv2.COLOR_RGB2BGR))
        body = png.tobytes() if ok else b""
        view["map"] = (view["seq"], body)
        return body
