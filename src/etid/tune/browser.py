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
def page(url: str, timeout_ms: float = 60_000):
    """A Playwright page on ``url``, loaded until the tuner's RMSE read-out is drawn."""
    from playwright.sync_api import sync_playwright

    exe = chromium_path()
    if exe is None:
        raise RuntimeError(missing())
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(exe), args=[*CHROMIUM_ARGS, MARKER])
        try:
            pg = browser.new_page(viewport=VIEWPORT)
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


ROUND_TRIP_JS = """
async ({cls, values}) => {
  const doc = Bokeh.documents[0];
  const slider = [...doc._all_models.values()].find(
    m => m.css_classes && m.css_classes.includes(cls));
  const sim = doc.get_model_by_name('tune-sim');
  const frame = () => new Promise(r => requestAnimationFrame(() => r()));
  const out = [];
  for (const v of values) {
    const changed = new Promise(resolve => {
      const slot = () => { sim.change.disconnect(slot); resolve(); };
      sim.change.connect(slot);
    });
    const t0 = performance.now();
    slider.value = v;
    await changed;
    await frame();
    await frame();
    out.push(performance.now() - t0);
  }
  return out;
}
"""
"""Times, in the page, from setting a slider's value (what dragging its handle does) to the
second animation frame after the new simulation arrived (the frame that shows it): browser →
server → exact simulator → server → browser → paint."""


def round_trips(pg: Any, parameter: str, positions: list[float]) -> list[float]:
    """Round-trip times [ms] for moving ``parameter``'s slider through ``positions``."""
    return list(
        pg.evaluate(ROUND_TRIP_JS, {"cls": f"tune-slider-{parameter}", "values": positions})
    )


def sim_data(pg: Any, column: str) -> list[float]:
    """A column of the page's simulation source, as the browser holds it."""
    return list(
        pg.evaluate(
            "(c) => Array.from(Bokeh.documents[0].get_model_by_name('tune-sim').data[c])",
            column,
        )
    )
