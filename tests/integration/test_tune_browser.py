"""``etid tune`` in a real browser: headless Chromium (the distribution's package) driven by
Playwright loads the page served on 127.0.0.1, follows the §5 guide to step 2, drags the
PBA_static slider with the mouse and checks that the simulation the panels draw, the pressure
panel's pixels and the RMSE read-out changed.

Skipped, with the reason, where Playwright or /usr/bin/chromium is missing (install:
``apt-get install chromium``; ``pip install -e '.[dev]'`` brings Playwright). The page's
screenshot is written to the test's temporary folder, and to ``docs/tune.png`` (the README's
picture) when ``ETID_UPDATE_SCREENSHOT=1``.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

pytest.importorskip("panel", reason="etid tune needs the [tune] extra (panel, bokeh)")

from etid.tune import browser

pytestmark = [
    pytest.mark.data,
    pytest.mark.skipif(browser.missing() is not None, reason=f"no browser: {browser.missing()}"),
]

DOCS_PNG = Path(__file__).resolve().parents[2] / "docs" / "tune.png"
TRIAL = "tube1_t4"


@pytest.fixture(scope="module")
def url(data_dir: Path):
    from etid.tune._etid import open_backend
    from etid.tune.app import serve
    from etid.tune.cli import free_port

    backend = open_backend(trial=TRIAL, data_dir=str(data_dir))
    port = free_port()
    server = serve(backend, port=port, show=False, threaded=True)
    try:
        yield f"http://127.0.0.1:{port}/"
    finally:
        server.stop()


def pressure_rmse(pg) -> str:
    """The read-out's pressure RMSE, as the page shows it."""
    return pg.locator('.tune-rmse td[data-signal="pressure_kPa"]').inner_text()


def test_moving_a_slider_redraws_the_panels_and_the_rmse(url: str, tmp_path: Path) -> None:
    from playwright.sync_api import expect

    with browser.page(url) as pg:
        # the guide: step 1 frames the phase plot; "Done" moves to step 2 (thresholds)
        expect(pg.get_by_text("Step 1 of 5: Adjust load line pressure intercept.")).to_be_visible()
        pg.get_by_role("button", name="Done ▶").click()
        pg.wait_for_function(
            "() => Bokeh.documents[0].get_model_by_name('tune-panel-pressure')"
            ".title.text.startsWith('▶')"
        )
        expect(pg.get_by_text("Step 2 of 5: Adjust stop-start thresholds.")).to_be_visible()

        # the live lines sit on Bokeh's overlay layer, clipped to their frames like the rest
        clipped = pg.evaluate(
            """() => { const out = []; const visit = (v) => { if (v == null) return;
                 if (v.model && String(v.model.name).startsWith('tune-panel-'))
                   for (const r of v.computed_renderer_views)
                     if (r.model.level === 'overlay' && r.model.type === 'GlyphRenderer')
                       out.push(r.needs_clip);
                 for (const c of v.child_views ?? []) visit(c); };
               for (const root of Bokeh.index) visit(root); return out; }"""
        )
        assert len(clipped) >= 14 and all(clipped)

        rmse_before = pressure_rmse(pg)
        sim_before = browser.sim_data(pg, "P")
        panel = pg.locator(".tune-panel-pressure")
        pixels_before = panel.screenshot()

        handle = pg.locator(".tune-slider-PBA_static .noUi-handle")
        box = handle.bounding_box()
        assert box is not None
        x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        pg.mouse.move(x, y)
        pg.mouse.down()
        pg.mouse.move(x + 70, y, steps=8)
        pg.mouse.up()

        cell = pg.locator('.tune-rmse td[data-signal="pressure_kPa"]')
        expect(cell).not_to_have_text(rmse_before, timeout=20_000)
        sim_after = browser.sim_data(pg, "P")
        assert len(sim_after) == len(sim_before)
        assert sim_after != sim_before
        pg.wait_for_timeout(500)  # the redraw's frame
        assert panel.screenshot() != pixels_before

        pg.mouse.move(5, 5)  # no slider tooltip in the picture
        pg.wait_for_timeout(300)
        shot = tmp_path / "tune.png"
        pg.screenshot(path=str(shot), full_page=True)
        assert shot.stat().st_size > 50_000  # a full page, not a blank one
        if os.environ.get("ETID_UPDATE_SCREENSHOT") == "1":
            DOCS_PNG.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(shot, DOCS_PNG)
