"""Probe: where a slider move's time goes, seen from the tuner's page.

Run from the repository root: ``python benchmarks/probe_tune_timeline.py`` (``--trial ID``,
``--moves N``, ``--no-nodelay``). Serves ``etid tune`` on 127.0.0.1, drives the page in
headless Chromium (as :mod:`etid.tune.browser` does for the benchmark) and, for each move of
Psource's slider, times in the page from setting the slider's value: the WebSocket frames it
sends and receives (count, first and last), the moment the simulation source changes, and the
two animation frames after it (:func:`etid.tune.browser.move_timelines`, the benchmark's own
timing; its end point is the second frame). Prints medians and
10th/90th percentiles [ms]; saves nothing.
"""

from __future__ import annotations

import argparse

import numpy as np
import panel as pn
from bench_tune import sweep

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
    "sent": "frames sent",
    "received": "frames received",
    "first_received": "first frame received",
    "last_received": "last frame received",
    "changed": "simulation source changed",
    "first_frame": "first animation frame",
    "second_frame": "second animation frame",
}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trial", default="tube1_t4")
    ap.add_argument("--moves", type=int, default=60)
    ap.add_argument("--no-nodelay", action="store_true", help="serve without TCP_NODELAY")
    args = ap.parse_args(argv)
    reason = browser.missing()
    if reason is not None:
        raise SystemExit(f"probe_tune_timeline: {reason}")
    pn.extension()
    backend = open_backend(trial=args.trial)
    port = free_port()
    server = serve(backend, port=port, show=False, threaded=True, nodelay=not args.no_nodelay)
    try:
        from playwright.sync_api import sync_playwright

        with sync_playwright() as pw:
            chromium = pw.chromium.launch(
                executable_path=str(browser.chromium_path()),
                args=[*browser.CHROMIUM_ARGS, browser.MARKER],
            )
            pg = chromium.new_page(viewport=browser.VIEWPORT)
            pg.add_init_script(COUNT_FRAMES_JS)
            pg.goto(f"http://127.0.0.1:{port}/", timeout=60_000)
            pg.wait_for_function(
                "() => window.Bokeh && Bokeh.documents.length > 0 && "
                "Bokeh.documents[0].get_model_by_name('tune-sim') !== null",
                timeout=60_000,
            )
            positions = sweep(TuneApp(backend, auto_poll=False), "Psource", args.moves)
            browser.move_timelines(pg, "Psource", positions[-3:])  # warm-up
            rows = browser.move_timelines(pg, "Psource", positions)
            chromium.close()
    finally:
        server.stop()
    nodelay = "without" if args.no_nodelay else "with"
    print(f"{args.moves} moves of Psource's slider on {args.trial}, {nodelay} TCP_NODELAY")
    print(f"{'from setting the slider to':28s} {'median':>8s} {'p10':>8s} {'p90':>8s}")
    for key, name in COLUMNS.items():
        col = np.array([r[key] for r in rows], float)
        unit = "" if name.startswith("frames") else " ms"
        print(
            f"{name:28s} {np.median(col):8.1f} {np.percentile(col, 10):8.1f} "
            f"{np.percentile(col, 90):8.1f}{unit}"
        )


if __name__ == "__main__":
    main()
