"""The dashboard: a live web page of a running fleet on 127.0.0.1 (``gaca dashboard``).

A :class:`~gaca_ros.client.FleetClient` folds the fleet's topics; a Tornado server (one
dependency, no others of its own) serves the page from ``static/`` (plain JavaScript and
SVG, nothing fetched from elsewhere) and ``/api/snapshot``, which the page polls: robots,
their routes as points, tasks with status and position, the event log, and the map when
there is one (``map_provider``, a hook for a fleet that runs on a map). ``POST
/api/tasks`` and ``/api/cancel`` are the page's submit and cancel forms; they answer at once
with the id, the fleet's confirmation shows up in the snapshot.
"""

from __future__ import annotations

import asyncio
import json
import threading
from pathlib import Path
from typing import Any, Callable

import tornado.httpserver
import tornado.web

from gaca_ros.client.requests import TaskRequest
from gaca_ros.client.view import FleetView

#: The dashboard's default port.
DEFAULT_PORT = 8765
#: Events in a snapshot (the newest).
SNAPSHOT_EVENTS = 60
STATIC = Path(__file__).resolve().parent / "static"
#: A map for the page: ``{"resolution", "origin": [x, y], "width", "height",
#: "occupied": [[col, row], ...]}`` in cells of the map frame, or None.
MapProvider = Callable[[], "dict[str, Any] | None"]


def snapshot(view: FleetView, fleet_map: dict[str, Any] | None = None) -> dict[str, Any]:
    """What the page draws, from a view (pure; the caller holds the view's lock)."""
    robots = []
    for info in view.robots():
        points = [list(info.pose)] + [list(p) for p in map(view.position, info.route)
                                      if p is not None]
        robots.append({**info.line(), "points": points})
    tasks = [{**info.line(), "position": None if info.position is None
              else list(info.position)} for info in view.tasks()]
    events = list(view.events)[-SNAPSHOT_EVENTS:]
    return {"version": view.version, "robots": robots, "tasks": tasks,
            "events": events[::-1], "map": fleet_map}


class _Snapshot(tornado.web.RequestHandler):
    def initialize(self, server: DashboardServer) -> None:
        self.server = server

    def get(self) -> None:
        self.set_header("Cache-Control", "no-store")
        self.write(self.server.snapshot())


class _Submit(_Snapshot):
    def post(self) -> None:
        try:
            body = json.loads(self.request.body or b"{}")
            robot = body.get("robot")
            request = TaskRequest([body.get("x"), body.get("y")], id=body.get("id") or None,
                                  robot=None if robot in (None, "") else robot)
            # answered at once: the fleet's confirmation shows in the snapshot
            self.server.client.submit_async(request.position, id=request.id,
                                            robot=request.robot)
        except (ValueError, TypeError, AttributeError) as exc:
            self.set_status(400)
            self.write({"error": str(exc)})
            return
        self.write({"id": request.id})


class _Cancel(_Snapshot):
    def post(self) -> None:
        try:
            task = json.loads(self.request.body or b"{}").get("id")
            self.server.client.cancel_async(task)
        except (ValueError, TypeError, AttributeError) as exc:
            self.set_status(400)
            self.write({"error": str(exc)})
            return
        self.write({"id": task})


class DashboardServer:
    """The page and its API on ``host:port`` for the fleet on ``domain``; ``start`` runs
    it on a thread of its own, ``close`` stops it (also a context manager)."""

    def __init__(self, *, domain: int | None = None, port: int = DEFAULT_PORT,
                 host: str = "127.0.0.1", keystore: str | Path | None = None,
                 map_provider: MapProvider | None = None) -> None:
        from gaca_ros.client import FleetClient

        self.client = FleetClient(domain=domain, keystore=keystore)
        self.host, self.port = host, port
        self._map = map_provider
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._http: tornado.httpserver.HTTPServer | None = None
        self._started = threading.Event()
        self._error: BaseException | None = None

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def snapshot(self) -> dict[str, Any]:
        fleet_map = self._map() if self._map is not None else None
        with self.client.lock:
            return snapshot(self.client.view, fleet_map)

    def app(self) -> tornado.web.Application:
        served = {"server": self}
        return tornado.web.Application([
            (r"/api/snapshot", _Snapshot, served),
            (r"/api/tasks", _Submit, served),
            (r"/api/cancel", _Cancel, served),
            (r"/()", tornado.web.StaticFileHandler, {"path": str(STATIC),
                                                     "default_filename": "index.html"}),
            (r"/static/(.*)", tornado.web.StaticFileHandler, {"path": str(STATIC)})])

    def start(self) -> None:
        """Serve on a thread of its own; raises ``OSError`` when the port is taken."""
        self._thread = threading.Thread(target=self._serve, name="gaca-dashboard",
                                        daemon=True)
        self._thread.start()
        self._started.wait(timeout=30)
        if self._error is not None:
            raise self._error

    def _serve(self) -> None:
        loop = self._loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        try:
            self._http = self.app().listen(self.port, address=self.host)
        except OSError as exc:
            self._error = exc
            self._started.set()
            return
        self._started.set()
        loop.run_forever()
        loop.close()

    def close(self) -> None:
        loop = self._loop
        if loop is not None and loop.is_running():
            def stop() -> None:
                if self._http is not None:
                    self._http.stop()
                loop.stop()

            loop.call_soon_threadsafe(stop)
            if self._thread is not None:
                self._thread.join(timeout=10)
        self.client.close()

    def __enter__(self) -> DashboardServer:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
