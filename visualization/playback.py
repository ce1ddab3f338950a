"""Playing a recorded scene: ONE viewer page, written as a self-contained offline HTML file or served
live by a meshcat server on one address.

The page (:func:`viewer_page`) inlines meshcat's viewer (``main.min.js``, three.js included) and adds a
legend (ships, current and wind, grid, north arrow, start and end markers), a clock that says when a
run ended early, a top-down/perspective camera switch (button or key ``p``), a fit of the harbour to
any window size and on resize, and a URL fragment to seek: ``#t=40`` shows trajectory time 40 s
paused; ``#camera=perspective`` starts in perspective; ``#legend=hide`` hides the legend (parts join
with ``&``). Offline the scene commands are inlined; live the same page receives the same commands,
in the same order, over the server's WebSocket. Either way the page sets itself up once it has
handled them all, so both show the same thing.
"""

from __future__ import annotations

import base64
import errno
import functools
import html
import ipaddress
import json
import math
import os
import socket
import uuid
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from fmu.errors import UserError, note
from fmu.files import check_output_file, check_suffix
from fmu.trajectory import Trajectory
from visualization.layout import HarborLayout
from visualization.output import write_files
from visualization.runs import input_files, load_trajectories
from visualization.scene import Legend, SceneRecorder, build_scene, scene_json, shown_stem

VIEWER_JS = Path(__import__("meshcat").__file__).parent / "viewer" / "dist" / "main.min.js"
SPEED_RANGE = (1e-6, 1e6)  # playback speed factor: beyond it the animation's times round to 0 or overflow
PORT_RANGE = (1, 65535)
HTML_SUFFIXES = (".html", ".htm")  # what --html writes (a trajectory --out ends in .csv, a --video in .mp4 or .gif)

_PAGE = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
  body {{ margin: 0; }}
  #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
  #berth-legend {{ position: absolute; left: 8px; top: 8px; max-width: 46vw; padding: 6px 10px; background: rgba(255,255,255,0.88);
    font: 13px sans-serif; color: #222; border-radius: 4px; pointer-events: auto; }}
  #berth-legend .swatch {{ display: inline-block; width: 14px; height: 10px; margin-right: 6px; border: 1px solid #444; }}
  #berth-legend .scene {{ font-size: 12px; color: #333; }}
  #berth-legend .ended {{ color: #b00; font-weight: bold; }}
  #berth-legend button {{ margin-top: 4px; font: 12px sans-serif; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<div id="berth-legend">
{legend}
<div id="berth-clock">t = 0.0 s</div>
<div id="berth-ended" class="ended"></div>
<button id="berth-camera" title="key p">perspective view</button>
</div>
<script>
{viewer_js}
</script>
<script>
var BERTH = {config};
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(function () {{
  var handled = 0, handle = viewer.handle_command_bytearray.bind(viewer);
  viewer.handle_command_bytearray = function (bytes) {{  // the page sets up once the whole scene is in
    handle(bytes);
    handled += 1;
    if (handled === BERTH.commands) berthSetup();
  }};
  if (BERTH.live) {{
    viewer.connect(location.protocol.replace("http", "ws") + "//" + location.host + "/");
    return;
  }}
  var commands = {commands};
  for (var i = 0; i < commands.length; i++) {{
    var raw = atob(commands[i]);
    var bytes = new Uint8Array(raw.length);
    for (var j = 0; j < raw.length; j++) bytes[j] = raw.charCodeAt(j);
    viewer.handle_command_bytearray(bytes);
  }}
}})();
</script>
</body>
</html>
"""

_SETUP = """
function berthSetup() {
  var THREE = MeshCat.THREE;
  var topDown = viewer.camera;               // the orthographic camera the scene commands installed
  var perspective = null;
  var pane = document.getElementById("meshcat-pane");
  function fit() {                           // frame the harbor: uniform scale, harbor centre at the pane centre
    var w = pane.offsetWidth, h = window.innerHeight;
    var b = BERTH.bounds, m = BERTH.margin;
    var s = Math.min(w / (b[2] - b[0] + 2 * m), h / (b[3] - b[1] + 2 * m));
    topDown.left = -w / (2 * s); topDown.right = w / (2 * s);
    topDown.top = h / (2 * s); topDown.bottom = -h / (2 * s);
    topDown.updateProjectionMatrix();
  }
  var resize = viewer.set_3d_pane_size.bind(viewer);
  viewer.set_3d_pane_size = function (w, h) { resize(w, h); if (viewer.camera === topDown) { fit(); viewer.set_dirty(); } };
  window.addEventListener("resize", function () { viewer.set_3d_pane_size(); });
  function useCamera(camera) {
    var node = viewer.scene_tree.find(["Cameras", "default", "rotated", "<object>"]);
    var parent = node.object.parent;         // swap the camera in place (meshcat's set_object rebuilds its GUI)
    parent.remove(node.object); parent.add(camera); node.object = camera;
    viewer.set_camera(camera);
    viewer.set_3d_pane_size();
    document.getElementById("berth-camera").textContent = camera === topDown ? "perspective view" : "top-down view";
  }
  function toggle() {
    if (viewer.camera === topDown) {
      if (perspective === null) {
        var b = BERTH.bounds, span = Math.max(b[2] - b[0], b[3] - b[1]);
        perspective = new THREE.PerspectiveCamera(45, 1, 0.05, 200);
        perspective.position.set(0.15 * span, 0.8 * span, 0.9 * span);  // rotated frame: above, from the south
      }
      useCamera(perspective);
    } else {
      topDown.position.set(0, BERTH.height, 1e-3 * BERTH.height);
      useCamera(topDown);
    }
  }
  document.getElementById("berth-camera").addEventListener("click", toggle);
  window.addEventListener("keydown", function (e) { if (e.key === "p") toggle(); });
  var clock = document.getElementById("berth-clock"), ended = document.getElementById("berth-ended");
  function tick() {                          // trajectory time, and the runs that ended early by then
    var t = Math.min(viewer.animator.time * BERTH.speed, BERTH.duration);
    clock.textContent = "t = " + t.toFixed(1) + " s of " + BERTH.duration.toFixed(1) + " s  (x" + BERTH.speed + ")";
    var lines = [];
    BERTH.ships.forEach(function (ship) {
      if (ship.ended && t >= ship.end - 1e-9) lines.push((BERTH.ships.length > 1 ? ship.name + " " : "") +
        "ended: " + ship.ended + " at t = " + ship.end.toFixed(1) + " s");
    });
    ended.textContent = lines.join("; ");
    requestAnimationFrame(tick);
  }
  viewer.set_3d_pane_size();
  tick();
  var query = {};
  location.hash.replace(/^#/, "").split("&").forEach(function (kv) {
    var p = kv.split("="); if (p[0]) query[p[0]] = decodeURIComponent(p[1] || "");
  });
  if (query.camera === "perspective") toggle();
  if (query.legend === "hide") document.getElementById("berth-legend").style.display = "none";
  if (query.t !== undefined && isFinite(parseFloat(query.t))) {
    viewer.animator.pause();
    viewer.animator.seek(parseFloat(query.t) / BERTH.speed);
    viewer.animator.display_progress(parseFloat(query.t) / BERTH.speed);
  }
  viewer.set_dirty();
  document.body.setAttribute("data-berth-ready", "1");
}
"""


def top_down_pixel(layout: HarborLayout, x: float, y: float, width: int, height: int) -> tuple[float, float]:
    """Where the offline page's top-down view draws the harbor point (x, y) in a width x height window
    (pixels from the top-left corner): the ``fit`` rule of the page, uniform scale, harbor centred, +Y up."""
    frame = scene_json(layout)
    xmin, ymin, xmax, ymax = frame["bounds"]
    margin = frame["margin"]
    scale = min(width / (xmax - xmin + 2 * margin), height / (ymax - ymin + 2 * margin))
    return width / 2 + (x - (xmin + xmax) / 2) * scale, height / 2 - (y - (ymin + ymax) / 2) * scale


MARKERS_ROW = "\u25cb start, \u25a1 end of each path (red \u25a1: the run ended early), red \u25cf contact"


def _legend_html(legend: list[Legend], scene: list[Legend]) -> str:
    """The legend's rows: one per ship, then what the scene draws (current, wind, grid, north, markers)."""
    rows = [f'<div class="ship"><span class="swatch" style="background:#{item.colour:06x}"></span>'
            f'{"ship %d: " % (i + 1) if len(legend) > 1 else ""}{html.escape(item.label)}</div>' for i, item in enumerate(legend)]
    rows += [f'<div class="scene {item.kind}"><span class="swatch" style="background:#{item.colour:06x}"></span>'
             f'{html.escape(item.label)}</div>' for item in scene]
    rows.append(f'<div class="scene markers">{html.escape(MARKERS_ROW)}</div>')
    return "\n".join(rows)


def viewer_page(rec: SceneRecorder, layout: HarborLayout, legend: list[Legend], speed: float, duration: float,
                title: str = "usv-berthing", live: bool = False) -> str:
    """The one viewer page, self-contained (loads nothing from the network): viewer, legend, clock,
    camera switch, and the scene inlined (``live=False``: the offline file) or received over the
    serving page's WebSocket (``live=True``: :func:`start_server`)."""
    commands = [] if live else [base64.b64encode(data).decode("ascii") for _, _, data in rec.commands]
    ships = [{"name": f"ship {i + 1}", "end": item.end, "ended": item.ended} for i, item in enumerate(legend)]
    config = {**scene_json(layout), "speed": speed, "duration": duration, "commands": len(rec.commands),
              "live": live, "ships": ships}
    viewer_js = VIEWER_JS.read_text(encoding="utf-8") + "\n" + _SETUP
    return _PAGE.format(
        title=html.escape(title),
        legend=_legend_html(legend, rec.legend),
        viewer_js=viewer_js.replace("</script", "<\\/script"),
        config=json.dumps(config).replace("</", "<\\/"),
        commands=json.dumps(commands),
    )


def check_speed(speed: float) -> float:
    """``speed`` if it is a finite factor within :data:`SPEED_RANGE`, else a UserError (``--speed``)."""
    low, high = SPEED_RANGE
    if isinstance(speed, bool) or not isinstance(speed, (int, float)) or not (math.isfinite(speed) and low <= speed <= high):
        raise UserError(f"must be a number from {low:g} to {high:g}, got {speed}", field="speed")
    return float(speed)


def check_listen_address(host: str, port: int) -> None:
    """Refuse a port outside :data:`PORT_RANGE`, and a host that is neither ``localhost`` nor an IP
    address of this machine (no name is looked up; a bind to port 0 that is closed at once tells)."""
    low, high = PORT_RANGE
    if isinstance(port, bool) or not isinstance(port, int) or not low <= port <= high:
        raise UserError(f"must be a port number from {low} to {high}, got {port}", field="port")
    if host == "localhost":
        return
    try:
        address = ipaddress.ip_address(host)
    except ValueError:
        raise UserError(f"{host!r} is not an IP address (give one of this machine's, e.g. 127.0.0.1, ::1 or localhost)",
                        field="host") from None
    family = socket.AF_INET6 if address.version == 6 else socket.AF_INET
    with socket.socket(family) as probe:
        try:
            probe.bind((host, 0))
        except OSError as exc:
            reason = "is not an address of this machine" if exc.errno == errno.EADDRNOTAVAIL else f"cannot be used ({exc.strerror})"
            raise UserError(f"{host} {reason}", field="host") from None
        probe.listen(1)
        _check_reachable(probe, family, host)


def _check_reachable(probe: socket.socket, family: int, host: str) -> None:
    """Refuse a ``host`` that Linux lets a server bind to but no browser can reach, a broadcast or
    multicast address (224.0.0.1, 255.255.255.255): a connection to the listening ``probe`` fails at
    once for those (ENETUNREACH), and for an address of this machine goes through the loopback."""
    with socket.socket(family) as client:
        client.settimeout(2.0)
        try:
            client.connect(probe.getsockname())
        except TimeoutError:
            return  # a firewall that drops it says nothing about the address
        except OSError as exc:
            raise UserError(f"{host} is not an address a browser can reach ({exc.strerror}): give one of this "
                            "machine's, e.g. 127.0.0.1, ::1 or localhost", field="host") from None


def web_url(host: str, port: int) -> str:
    """The viewer's address: ``http://HOST:PORT/static/``, an IPv6 host in brackets."""
    return f"http://{f'[{host}]' if ':' in host else host}:{port}/static/"


def _scene_for(inputs: Iterable[str | os.PathLike], speed: float) -> tuple[list[Trajectory], SceneRecorder, HarborLayout, list[Legend], float]:
    check_speed(speed)
    trajectories = load_trajectories(inputs)
    rec, layout, legend, duration = build_scene(trajectories, speed)
    return trajectories, rec, layout, legend, duration


def export_html(inputs: Iterable[str | os.PathLike], out_html: str | os.PathLike, speed: float = 1.0) -> Path:
    """Write the offline viewer of the trajectories (CSV files and/or run directories) to ``out_html``,
    whose folder must exist (docs/reliability.md: the folder of an output file is never made)."""
    out = check_output_file(check_suffix(out_html, HTML_SUFFIXES, "the viewer page", field="html"), field="html")
    trajectories, rec, layout, legend, duration = _scene_for(inputs, speed)
    page = viewer_page(rec, layout, legend, speed, duration, page_title(trajectories)).encode("utf-8")
    write_files(out.parent, {out.name: page}, "HTML file", inputs=input_files(trajectories))
    return out


def page_title(trajectories: list[Trajectory]) -> str:
    return "usv-berthing: " + ", ".join(shown_stem(t.path) for t in trajectories)


def quiet_access_log(handler: Any) -> None:
    """tornado's access log for the viewer's server: requests that failed in the server (5xx) only,
    as a warning; the page's own requests (a browser's /favicon.ico 404, every 200) say nothing."""
    import logging

    if handler.get_status() >= 500:
        logging.getLogger("tornado.access").warning("%d %s %.0f ms", handler.get_status(), handler._request_summary(),
                                                    1000.0 * handler.request.request_time())


def _bridge_class() -> type:
    """meshcat's ZMQWebSocketBridge serving the one viewer page: at ``/static/`` the page of
    :func:`viewer_page` (live), at ``/`` a WebSocket that sends each browser the scene's commands
    in their recorded order, nothing said on stderr per connection or request (meshcat prints
    "opened: <WebSocketHandler ...>"; tornado logs a browser's 404 for /favicon.ico and every refused
    request's reason, "... is not in root static directory"; a 5xx is still logged), and listening
    on its ``host`` only (meshcat's own ``app.listen(port)`` binds every interface, 0.0.0.0 and [::])."""
    import tornado.web
    import tornado.websocket
    from meshcat.servers.zmqserver import StaticFileHandlerNoCache, VIEWER_ROOT, ZMQWebSocketBridge

    class Quiet:
        """A request refused (4xx: a path outside the viewer's folder is 403, a missing file 404) is said to the
        browser, not on stderr; a failure inside the server (5xx, any other exception) is still logged."""

        def log_exception(self, typ: Any, value: Any, tb: Any) -> None:
            if isinstance(value, tornado.web.HTTPError) and value.status_code < 500:
                return
            super().log_exception(typ, value, tb)  # type: ignore[misc]

    class Static(Quiet, StaticFileHandlerNoCache):
        pass

    class SceneSocket(Quiet, tornado.websocket.WebSocketHandler):
        def initialize(self, bridge: Any) -> None:
            self.bridge = bridge

        def open(self) -> None:
            self.bridge.websocket_pool.add(self)
            for data in self.bridge.scene_commands:
                self.write_message(data, binary=True)

        def on_message(self, message: Any) -> None:  # the page sends nothing; meshcat's image capture is not used
            pass

        def on_close(self) -> None:
            self.bridge.websocket_pool.discard(self)

    class Page(Quiet, tornado.web.RequestHandler):
        def initialize(self, bridge: Any) -> None:
            self.bridge = bridge

        def get(self) -> None:
            self.set_header("Content-Type", "text/html; charset=utf-8")
            self.set_header("Cache-Control", "no-store")
            self.write(self.bridge.page)

    class NoIcon(Quiet, tornado.web.RequestHandler):
        def get(self) -> None:
            self.set_status(204)

    class HostBridge(ZMQWebSocketBridge):
        scene_commands: list[bytes] = []
        page = b""

        def make_app(self) -> Any:
            app = tornado.web.Application([
                (r"/static/(?:index\.html)?", Page, {"bridge": self}),
                (r"/static/(.*)", Static, {"path": VIEWER_ROOT}),
                (r"/favicon\.ico", NoIcon),
                (r"/", SceneSocket, {"bridge": self}),
            ], log_function=quiet_access_log)
            app.listen = functools.partial(app.listen, address=self.host)
            return app

    return HostBridge


def start_server(rec: SceneRecorder, host: str = "127.0.0.1", port: int = 7000, page: str = "") -> Any:
    """A meshcat bridge serving the viewer page ``page`` (:func:`viewer_page` with ``live=True``)
    and the scene at http://host:port/static/ (not yet running), bound to ``host`` alone
    (docs/reliability.md). A port out of range or in use, and a host that is not an address of
    this machine, are UserErrors naming it; the zmq side is an in-process socket, so there is no
    second port and nothing else listens."""
    check_listen_address(host, port)
    try:
        bridge = _bridge_class()(zmq_url=f"inproc://berth-view-{uuid.uuid4().hex}", host=host, port=port)
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise UserError(f"{host}:{port} is already in use; choose another port", field="port") from None
        raise UserError(f"cannot listen on {host}:{port} ({exc.strerror})", field="port") from None
    bridge.web_url = web_url(host, port)
    bridge.scene_commands = [data for _, _, data in rec.commands]
    bridge.page = page.encode("utf-8")
    return bridge


def serve(inputs: Iterable[str | os.PathLike], host: str = "127.0.0.1", port: int = 7000, speed: float = 1.0) -> int:
    """Serve the scene with meshcat on ``host`` alone until interrupted; prints the URL on stdout."""
    check_listen_address(host, port)  # before the trajectories are read: a bad flag costs nothing
    trajectories, rec, layout, legend, duration = _scene_for(inputs, speed)
    page = viewer_page(rec, layout, legend, speed, duration, page_title(trajectories), live=True)
    bridge = start_server(rec, host, port, page)
    print(bridge.web_url, flush=True)
    for item in legend:
        note(f"  #{item.colour:06x}  {item.label}")
    note(f"playing {len(trajectories)} trajectories, {duration:g} s at x{speed:g} (replay: Open Controls > Animations > play); Ctrl-C stops")
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass
    return 0
