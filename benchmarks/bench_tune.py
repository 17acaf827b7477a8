"""Benchmark of ``etid tune``: latency from a slider move to the redrawn panels.

Run from the repository root, in the project's environment::

    python benchmarks/bench_tune.py              # writes benchmarks/results/tune.txt
    python benchmarks/bench_tune.py --no-browser --no-save
    python benchmarks/bench_tune.py --no-nodelay     # the same without TCP_NODELAY (not saved)
    python benchmarks/bench_tune.py --no-whole-messages  # Bokeh's frame-by-frame sends (not saved)
    python benchmarks/probe_tune_timeline.py     # where a move's time goes, in the page

What it measures, on tube1_t4 (the built-in ``demo`` when the lab's data is absent) with the
author's hand-tuned start, over the fit's 8 s window (the exact simulator: 32 000 steps of
0.25 ms, every 40th recorded for the panels plus the trial's ~400 sample times):

1. **server, compute**: :meth:`Backend.simulate` (exact simulator + RMSE as etid fit scores it);
2. **server, callback**: a slider's value set on the page attached to a Bokeh document, to the
   panels' sources and the RMSE read-out replaced (Panel's watchers, the exact simulator,
   the new columns, the Bokeh models' change events);
3. **server, message**: serialising that change as the PATCH-DOC message the server sends;
4. **browser round trip** (headless Chromium driven by Playwright, the page served on
   127.0.0.1): from setting the slider model's value in the page, as dragging its handle
   does, to the second animation frame after the new simulation arrived (the frame that
   shows it).

Each is timed over ``--moves`` slider positions swept back and forth across Psource's and
PBA_static's Table 1 ranges; medians and 90th percentiles are reported against the target
of 50 ms (median). The output is printed and, unless ``--no-save``, written to
``benchmarks/results/tune.txt`` (overwritten).
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

import bokeh
import numpy as np
import panel as pn
from _report import environment, publish
from bokeh.document import Document
from bokeh.protocol import Protocol

from etid.tune import browser, scales
from etid.tune._etid import EtidError, open_backend
from etid.tune.app import TuneApp, serve
from etid.tune.cli import free_port

TARGET_MS = 50.0
RESULTS = Path(__file__).resolve().parent / "results" / "tune.txt"
PARAMETERS = ("Psource", "PBA_static")


def sweep(app: TuneApp, name: str, n: int) -> list[float]:
    """``n`` slider positions across 90 % of a parameter's range, back and forth (no two
    consecutive positions equal)."""
    a, b = scales.position_range(app.specs[name])
    half = np.linspace(a + 0.05 * (b - a), b - 0.05 * (b - a), max(3, n // 2 + 1))
    cycle = np.concatenate([half, half[-2:0:-1]])
    return [float(u) for u in np.resize(cycle, n)]


def stats(t_ms: list[float]) -> tuple[float, float, float]:
    a = np.asarray(t_ms)
    return float(np.median(a)), float(np.percentile(a, 90)), float(a.max())


def server_side(trial: str, moves: int) -> tuple[dict[str, list[float]], str]:
    backend = open_backend(trial=trial)
    app = TuneApp(backend, auto_poll=False)
    doc = Document()
    doc.add_root(app.view().get_root(doc))
    events: list = []
    doc.on_change(lambda event: events.append(event))
    protocol = Protocol()
    out: dict[str, list[float]] = {"compute": [], "callback": [], "message": []}
    for name in PARAMETERS:
        slider = app.sliders[name]
        positions = sweep(app, name, moves)
        slider.value = positions[1]  # warm-up, away from the first position
        for u in positions:
            values = {**app.values, name: scales.from_position(app.specs[name], u)}
            t0 = time.perf_counter()
            backend.simulate(values)
            out["compute"].append(1e3 * (time.perf_counter() - t0))
            events.clear()
            t0 = time.perf_counter()
            slider.value = u
            out["callback"].append(1e3 * (time.perf_counter() - t0))
            t0 = time.perf_counter()
            msg = protocol.create("PATCH-DOC", list(events))
            _ = (msg.header_json, msg.metadata_json, msg.content_json, list(msg.buffers))
            out["message"].append(1e3 * (time.perf_counter() - t0))
    n_rows = len(app.panels.sim.data["t"])
    return out, f"{backend.describe()}; panels' simulation source: {n_rows} rows × 13 columns"


def browser_side(
    trial: str, moves: int, nodelay: bool = True, whole_messages: bool = True
) -> tuple[list[float], dict[str, float]] | str:
    """Round trips [ms] in headless Chromium, and the page's main-thread CPU per move [ms]
    (Chrome's ProcessTime, ScriptDuration, RecalcStyleDuration and LayoutDuration: time the
    page's thread spent, which other processes' load does not inflate as it does waits)."""
    reason = browser.missing()
    if reason is not None:
        return reason
    backend = open_backend(trial=trial)
    port = free_port()
    server = serve(
        backend,
        port=port,
        show=False,
        threaded=True,
        nodelay=nodelay,
        whole_messages=whole_messages,
    )
    try:
        times: list[float] = []
        with browser.page(f"http://127.0.0.1:{port}/") as pg:
            cdp = pg.context.new_cdp_session(pg)
            cdp.send("Performance.enable")
            probe = TuneApp(backend, auto_poll=False)
            keys = ("ProcessTime", "ScriptDuration", "RecalcStyleDuration", "LayoutDuration")
            spent = dict.fromkeys(keys, 0.0)
            for name in PARAMETERS:
                positions = sweep(probe, name, moves)
                browser.round_trips(pg, name, positions[-3:])  # warm-up
                m0, c0, s0 = _metrics(cdp), browser.cpu_seconds(), time.process_time()
                times += browser.round_trips(pg, name, positions)
                m1, c1, s1 = _metrics(cdp), browser.cpu_seconds(), time.process_time()
                for k in keys:
                    spent[k] += m1.get(k, math.nan) - m0.get(k, math.nan)
                spent["browser"] = spent.get("browser", 0.0) + c1 - c0
                spent["python"] = spent.get("python", 0.0) + s1 - s0
            cpu = {k: 1e3 * v / len(times) for k, v in spent.items()}
        return times, cpu
    finally:
        server.stop()


def _metrics(cdp) -> dict[str, float]:
    return {m["name"]: float(m["value"]) for m in cdp.send("Performance.getMetrics")["metrics"]}


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trial", default="tube1_t4")
    ap.add_argument("--moves", type=int, default=100, help="slider moves per parameter")
    ap.add_argument("--no-browser", action="store_true", help="server side only")
    ap.add_argument("--no-save", action="store_true", help="print only")
    ap.add_argument(
        "--no-nodelay",
        action="store_true",
        help="serve without TCP_NODELAY on the WebSocket (the comparison; implies --no-save)",
    )
    ap.add_argument(
        "--no-whole-messages",
        action="store_true",
        help="let Bokeh send a message frame by frame under its write lock (the comparison; "
        "implies --no-save)",
    )
    args = ap.parse_args(argv)
    trial = args.trial
    try:
        open_backend(trial=trial)
    except EtidError:
        trial = "demo"
    pn.extension()
    load_before = os.getloadavg()
    server, what = server_side(trial, args.moves)
    rows = [
        ("server: `Backend.simulate` (exact simulator + RMSE)", server["compute"]),
        ("server: slider value → sources and read-out replaced", server["callback"]),
        ("server: PATCH-DOC message serialised", server["message"]),
    ]
    cpu: dict[str, float] = {}
    if args.no_browser:
        browser_times: list[float] | str = "not run (--no-browser)"
    else:
        measured = browser_side(
            trial,
            args.moves,
            nodelay=not args.no_nodelay,
            whole_messages=not args.no_whole_messages,
        )
        browser_times = measured if isinstance(measured, str) else measured[0]
        cpu = {} if isinstance(measured, str) else measured[1]
    if isinstance(browser_times, list):
        rows.append(("browser round trip: slider → server → redraw painted", browser_times))

    load_after = os.getloadavg()
    n = 2 * args.moves
    lines = [
        "# etid tune: latency from a slider move to the redraw",
        "",
        f"trial {trial}: {what}",
        f"{n} slider moves ({args.moves} each across {' and '.join(PARAMETERS)}); target: "
        f"median ≤ {TARGET_MS:g} ms from slider event to redraw",
        "",
        "| stage | median [ms] | p90 [ms] | max [ms] |",
        "| --- | ---: | ---: | ---: |",
    ]
    for label, t in rows:
        med, p90, mx = stats(t)
        lines.append(f"| {label} | {med:.2f} | {p90:.2f} | {mx:.1f} |")
    if isinstance(browser_times, str):
        lines += ["", f"browser round trip: {browser_times}"]
    else:
        med = stats(browser_times)[0]
        verdict = "meets" if med <= TARGET_MS else "MISSES"
        lines += [
            "",
            f"browser round trip median {med:.1f} ms: {verdict} the {TARGET_MS:g} ms target",
            "",
            "CPU time per move (mean; other processes' load does not inflate it as it does the "
            f"waits): all of Chromium's processes {cpu['browser']:.1f} ms, of which the page's "
            f"renderer {cpu['ProcessTime']:.1f} ms (main thread: script "
            f"{cpu['ScriptDuration']:.1f} ms, style {cpu['RecalcStyleDuration']:.1f} ms, "
            f"layout {cpu['LayoutDuration']:.1f} ms, as wall time); this Python process (the "
            f"server and Playwright's client) {cpu['python']:.1f} ms",
        ]
    lines += [
        "",
        f"load average (1 min) before/after: {load_before[0]:.2f} / {load_after[0]:.2f} on "
        f"{os.cpu_count()} CPUs (the machine is shared: other processes' load slows the "
        "browser's redraw most)",
        environment(
            {"panel": pn.__version__, "bokeh": bokeh.__version__},
            f"browser: {browser.chromium_path() or 'none'} (headless, software rendering)",
        ),
    ]
    return publish(
        lines, RESULTS, save=not (args.no_save or args.no_nodelay or args.no_whole_messages)
    )


if __name__ == "__main__":
    main()
