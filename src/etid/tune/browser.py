"""A headless Chromium on the tuner's page, for the browser test and the latency benchmark.

Uses the distribution's Chromium (Debian: ``apt-get install chromium``) through Playwright's
Python package; Playwright's own browser downloads are never needed.

>>> available() in (True, False)
True
"""

from __future__ import annotations

import os
import shutil
from contextlib import contextmanager
from pathlib import Path
from typing import Any

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
VIEWPORT = {"width": 1500, "height": 1200}
MARKER = f"--class=etid-tune-{os.getpid()}"
"""An inert switch (the X11 window class) that tells this process's Chromium apart."""


def chromium_path() -> Path | None:
    """The distribution's Chromium, if installed."""
    if CHROMIUM.is_file():
        return CHROMIUM
    found = shutil.which("chromium")
    return Path(found) if found else None


def missing() -> str | None:
    """Why no browser test can run here (None: it can)."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the Python package playwright is not installed (pip install playwright)"
    if chromium_path() is None:
        return f"no Chromium at {CHROMIUM} (Debian/Ubuntu: apt-get install chromium)"
    return None


def available() -> bool:
    return missing() is None


@contextmanager
def page(url: str, timeout_ms: float = 60_000, init_script: str | None = None):
    """A Playwright page on ``url``, loaded until the tuner's RMSE read-out is drawn;
    ``init_script`` runs in the page before its own scripts (a probe's instrumentation)."""
    from playwright.sync_api import sync_playwright

    exe = chromium_path()
    if exe is None:
        raise RuntimeError(missing())
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(exe), args=[*CHROMIUM_ARGS, MARKER])
        try:
            pg = browser.new_page(viewport=VIEWPORT)
            if init_script is not None:
                pg.add_init_script(init_script)
            pg.goto(url, timeout=timeout_ms)
            pg.wait_for_selector(".tune-rmse td[data-signal]", timeout=timeout_ms)
            pg.wait_for_function(
                "() => window.Bokeh && Bokeh.documents.length > 0 && "
                "Bokeh.documents[0].get_model_by_name('tune-sim') !== null",
                timeout=timeout_ms,
            )
            yield pg
        finally:
            browser.close()


def cpu_seconds() -> float:
    """CPU time [s] used so far by the Chromium that :func:`page` launched, all its processes
    (browser, renderer, GPU/compositor, utilities) together; Linux only (``/proc``), NaN
    elsewhere."""
    proc = Path("/proc")
    if not proc.is_dir():
        return float("nan")
    tick = os.sysconf("SC_CLK_TCK")
    parents: dict[int, int] = {}
    cpu: dict[int, float] = {}
    roots = set()
    for d in proc.iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmdline = (d / "cmdline").read_bytes()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        pid = int(d.name)
        parents[pid] = int(fields[1])
        cpu[pid] = (int(fields[11]) + int(fields[12])) / tick
        if MARKER.encode() in cmdline:
            roots.add(pid)
    total, frontier = 0.0, set(roots)
    seen: set[int] = set()
    while frontier:
        pid = frontier.pop()
        if pid in seen:
            continue
        seen.add(pid)
        total += cpu.get(pid, 0.0)
        frontier |= {c for c, parent in parents.items() if parent == pid}
    return total if roots else float("nan")


MOVE_TIMELINE_JS = """
async ({cls, values}) => {
  const doc = Bokeh.documents[0];
  const slider = [...doc._all_models.values()].find(
    m => m.css_classes && m.css_classes.includes(cls));
  const sim = doc.get_model_by_name('tune-sim');
  const frame = () => new Promise(r => requestAnimationFrame(() => r()));
  const frames = window._etid_ws;  // WebSocket frames, where a probe counts them
  const out = [];
  for (const v of values) {
    if (frames) { frames.length = 0; }
    let tc = 0;
    const changed = new Promise(resolve => {
      const slot = () => { tc = performance.now(); sim.change.disconnect(slot); resolve(); };
      sim.change.connect(slot);
    });
    const t0 = performance.now();
    slider.value = v;
    await changed;
    await frame();
    const t1 = performance.now();
    await frame();
    const t2 = performance.now();
    const got = (frames || []).filter(x => x[0] === "recv");
    out.push({
      start_epoch: performance.timeOrigin + t0,
      changed: tc - t0, first_frame: t1 - t0, second_frame: t2 - t0,
      sent: (frames || []).filter(x => x[0] === "send").length, received: got.length,
      first_received: got.length ? got[0][1] - t0 : NaN,
      last_received: got.length ? got[got.length - 1][1] - t0 : NaN,
    });
  }
  return out;
}
"""
"""Times [ms], in the page, from setting a slider's value (what dragging its handle does) to
the simulation source's change and the two animation frames after it (the second shows the
redraw: browser → server → exact simulator → server → browser → paint); with WebSocket
frames counted in ``window._etid_ws`` (``benchmarks/probe_tune_timeline.py``) also their
count and the first and last received; ``start_epoch`` is the move's start on the Unix clock
[ms], for lining the page's times up with the server's."""


def move_timelines(pg: Any, parameter: str, positions: list[float]) -> list[dict[str, float]]:
    """One :data:`MOVE_TIMELINE_JS` record per move of ``parameter``'s slider."""
    return list(
        pg.evaluate(MOVE_TIMELINE_JS, {"cls": f"tune-slider-{parameter}", "values": positions})
    )


def round_trips(pg: Any, parameter: str, positions: list[float]) -> list[float]:
    """Round-trip times [ms] for moving ``parameter``'s slider through ``positions``: to the
    second animation frame after the new simulation arrived (the frame that shows it)."""
    return [r["second_frame"] for r in move_timelines(pg, parameter, positions)]


def sim_data(pg: Any, column: str) -> list[float]:
    """A column of the page's simulation source, as the browser holds it."""
    return list(
        pg.evaluate(
            "(c) => Array.from(Bokeh.documents[0].get_model_by_name('tune-sim').data[c])",
            column,
        )
    )
