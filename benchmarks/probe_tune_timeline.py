"""Probe: where a slider move's time goes, seen from the tuner's page.

Run from the repository root: ``python benchmarks/probe_tune_timeline.py`` (``--trial ID``,
``--moves N``, ``--no-nodelay``, ``--no-whole-messages``). Serves ``etid tune`` on
127.0.0.1, drives the page in headless Chromium (:func:`etid.tune.browser.page`, as for the
benchmark) and, for each move of Psource's slider, times from setting the slider's value in
the page: on the server, the page's message received, the slider's re-simulation and redraw
(``TuneApp._refresh``) started and ended, and the first and last WebSocket frame written; in
the page, the frames it sends and receives (count, first and last), the moment the simulation
source changes, and the two animation frames after it
(:func:`etid.tune.browser.move_timelines`, the benchmark's own timing; its end point is the
second frame). Server and page times are lined up on the machine's clock. Prints medians and
10th/90th percentiles [ms]; saves nothing.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import panel as pn
from bench_tune import sweep

from etid.tune import app as tune_app
from etid.tune import browser
from etid.tune._etid import open_backend
from etid.tune.app import TuneApp, serve
from etid.tune.cli import free_port

COUNT_FRAMES_JS = """
window._etid_ws = [];
const send = WebSocket.prototype.send;
WebSocket.prototype.send = function (d) {
  window._etid_ws.push(["send", performance.now()]);
  return send.call(this, d);
};
const Native = window.WebSocket;
window.WebSocket = function (...args) {
  const ws = new Native(...args);
  ws.addEventListener("message", () => window._etid_ws.push(["recv", performance.now()]));
  return ws;
};
window.WebSocket.prototype = Native.prototype;
Object.assign(window.WebSocket, Native);
"""

COLUMNS = {
    "server_received": "server: message received",
    "refresh_started": "server: refresh started",
    "refresh_ended": "server: refresh ended",
    "first_written": "server: first frame written",
    "last_written": "server: last frame written",
    "sent": "frames sent",
    "received": "frames received",
    "first_received": "first frame received",
    "last_received": "last frame received",
    "changed": "simulation source changed",
    "first_frame": "first animation frame",
    "second_frame": "second animation frame",
}


def record_server_times() -> dict[str, list[float]]:
    """Unix times [ms] of the server's steps, appended as they happen (the probe's own
    wrappers around Bokeh's message handler, the app's refresh and Tornado's frame writer)."""
    from bokeh.server.views.ws import WSHandler
    from tornado.websocket import WebSocketProtocol13

    times: dict[str, list[float]] = {"received": [], "started": [], "ended": [], "written": []}
    on_message, refresh = WSHandler.on_message, tune_app.TuneApp._refresh
    write_frame = WebSocketProtocol13._write_frame

    async def timed_on_message(self, fragment):
        times["received"].append(1e3 * time.time())
        return await on_message(self, fragment)

    def timed_refresh(self, changed):
        times["started"].append(1e3 * time.time())
        refresh(self, changed)
        times["ended"].append(1e3 * time.time())

    def timed_write_frame(self, *args, **kwargs):
        times["written"].append(1e3 * time.time())
        return write_frame(self, *args, **kwargs)

    WSHandler.on_message = timed_on_message
    tune_app.TuneApp._refresh = timed_refresh
    WebSocketProtocol13._write_frame = timed_write_frame
    return times


def add_server_times(rows: list[dict], times: dict[str, list[float]]) -> None:
    """Each move's server steps [ms from the move], from the records between its start and
    the next move's (NaN where none fell in between)."""
    starts = [r["start_epoch"] for r in rows] + [np.inf]
    for i, row in enumerate(rows):
        a, b = starts[i], starts[i + 1]
        got = {k: [t - a for t in v if a <= t < b] for k, v in times.items()}
        first = {k: (v[0] if v else np.nan) for k, v in got.items()}
        row["server_received"] = first["received"]
        row["refresh_started"] = first["started"]
        row["refresh_ended"] = first["ended"]
        row["first_written"] = first["written"]
        row["last_written"] = got["written"][-1] if got["written"] else np.nan


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trial", default="tube1_t4")
    ap.add_argument("--moves", type=int, default=60)
    ap.add_argument("--no-nodelay", action="store_true", help="serve without TCP_NODELAY")
    ap.add_argument("--no-whole-messages", action="store_true", help="Bokeh's frame-by-frame sends")
    args = ap.parse_args(argv)
    reason = browser.missing()
    if reason is not None:
        raise SystemExit(f"probe_tune_timeline: {reason}")
    pn.extension()
    backend = open_backend(trial=args.trial)
    port = free_port()
    server_times = record_server_times()
    server = serve(
        backend,
        port=port,
        show=False,
        threaded=True,
        nodelay=not args.no_nodelay,
        whole_messages=not args.no_whole_messages,
    )
    try:
        with browser.page(f"http://127.0.0.1:{port}/", init_script=COUNT_FRAMES_JS) as pg:
            positions = sweep(TuneApp(backend, auto_poll=False), "Psource", args.moves)
            browser.move_timelines(pg, "Psource", positions[-3:])  # warm-up
            for v in server_times.values():
                v.clear()
            rows = browser.move_timelines(pg, "Psource", positions)
    finally:
        server.stop()
    add_server_times(rows, server_times)
    nodelay = "without" if args.no_nodelay else "with"
    whole = "frame by frame" if args.no_whole_messages else "whole"
    print(
        f"{args.moves} moves of Psource's slider on {args.trial}, {nodelay} TCP_NODELAY, "
        f"messages sent {whole}"
    )
    print(f"{'from setting the slider to':28s} {'median':>8s} {'p10':>8s} {'p90':>8s}")
    for key, name in COLUMNS.items():
        col = np.array([r[key] for r in rows], float)
        unit = "" if name.startswith("frames") else " ms"
        print(
            f"{name:28s} {np.nanmedian(col):8.1f} {np.nanpercentile(col, 10):8.1f} "
            f"{np.nanpercentile(col, 90):8.1f}{unit}"
        )


if __name__ == "__main__":
    main()
