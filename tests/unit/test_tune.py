"""``etid tune`` without a browser: the adapter (sliders, exact simulator, RMSE as the fit
scores it, parameter files, intervals), the page's logic (a slider move re-simulates and
replaces the panels' data, the RMSE read-out follows, reset, best offsets), the seed's §5
steps, a fit from the sliders in a worker process, the CLI wiring and the notebook display.

On the built-in ``demo`` trial (no lab data needed), except two starts from the lab's data.
Everything from etid comes through the tuner's adapter, :mod:`etid.tune._etid`."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("panel", reason="etid tune needs the [tune] extra (panel, bokeh)")

import panel as pn

from etid.cli import main
from etid.tune import scales
from etid.tune._etid import (
    DEFAULT_FREE,
    DEFAULT_NUISANCE,
    FIT_FULL,
    FIT_LOCAL,
    FIT_POLISH,
    REGISTRY,
    EtidError,
    load_fit,
    load_trial,
    open_backend,
    parameter_set,
    read_intervals,
)
from etid.tune.app import TuneApp, websocket_whole_messages, websocket_without_delay
from etid.tune.fitjob import FINISHED, RUNNING, STOPPED
from etid.tune.panels import HIGHLIGHT_COLOR, sim_columns
from etid.tune.steps import DONE, SKIPPED, STEPS, TODO, Guide

SEED = Path(__file__).resolve().parents[3] / "shared" / "seed" / "000_0e394e1cf955aa6d.txt"


@pytest.fixture(scope="module")
def backend():
    return open_backend(trial="demo")


@pytest.fixture
def app(backend):
    return TuneApp(backend, auto_poll=False)


def rmse_cells(app: TuneApp) -> dict[str, str]:
    """The read-out's 'now' cells, as the page shows them."""
    return dict(re.findall(r'data-signal="(\w+)">([^<]*)<', app.rmse_pane.object))


# ---- the adapter ----------------------------------------------------------------------------
def test_sliders_are_the_registry_free_and_nuisance_parameters(backend) -> None:
    assert backend.free == DEFAULT_FREE
    assert backend.nuisance == DEFAULT_NUISANCE
    for name, spec in backend.specs.items():
        p = REGISTRY[name]
        assert spec.unit == p.unit
        assert spec.log == (p.scale == "log")
        lo, hi = backend.problem.bounds(name)
        assert (spec.lo, spec.hi) == (min(lo, spec.start), max(hi, spec.start))
    # Table 1's ranges where the registry has them
    assert (backend.specs["PBA_static"].lo, backend.specs["PBA_static"].hi) == (107000.0, 118500.0)
    assert backend.specs["Rsource"].log and backend.specs["flow_gain"].log


def test_wide_bounds_on_request() -> None:
    wide = open_backend(trial="demo", bounds="wide")
    assert (wide.specs["Psource"].lo, wide.specs["Psource"].hi) == REGISTRY["Psource"].wide_bounds
    assert wide.specs["Kdrag"].hi > open_backend(trial="demo").specs["Kdrag"].hi


def test_a_start_outside_the_bounds_widens_its_slider(tmp_path: Path, backend) -> None:
    path = backend.write_parameter_file(tmp_path / "k.toml", {"Kdrag": 9.0})
    spec = open_backend(trial="demo", params=str(path)).specs["Kdrag"]
    assert spec.widened and spec.hi == 9.0 and spec.lo == REGISTRY["Kdrag"].bounds[0]


def test_rmse_is_the_fits_exact_score(backend) -> None:
    for values in (backend.start_values, {**backend.start_values, "Psource": 1.3e5}):
        run = backend.simulate(values)
        expected = backend.problem.exact_scores(values).as_dict()
        assert run.rmse == pytest.approx(expected, rel=1e-12)


def test_simulate_follows_the_values(backend) -> None:
    a = backend.simulate(backend.start_values)
    b = backend.simulate({"Psource": 1.3e5})
    assert not np.allclose(a.columns["L"], b.columns["L"])
    assert b.rmse["pressure_kPa"] != a.rmse["pressure_kPa"]
    # the panels' rows cover the window in data time, 10 ms apart
    assert a.t_s[0] == pytest.approx(backend.start_values["t_start"])
    assert np.diff(a.t_s) == pytest.approx(np.full(len(a.t_s) - 1, 1e-2))
    assert a.t_s[-1] >= backend.problem.t[-1] - 1e-2


def test_bad_options_are_one_line_errors() -> None:
    with pytest.raises(EtidError, match="bounds"):
        open_backend(trial="demo", bounds="loose")
    with pytest.raises(EtidError, match="needs --trial"):
        open_backend()
    with pytest.raises(EtidError, match="t-end"):
        open_backend(trial="demo", t_end=-1.0)


# ---- scales ---------------------------------------------------------------------------------
def test_log_and_linear_positions_round_trip(backend) -> None:
    for name in ("Rsource", "flow_gain", "Psource", "P_offset"):
        spec = backend.specs[name]
        for x in (spec.lo, 0.5 * (spec.lo + spec.hi), spec.hi):
            assert scales.from_position(spec, scales.to_position(spec, x)) == pytest.approx(x)
    r = backend.specs["Rsource"]
    assert scales.to_position(r, 1e8) == pytest.approx(8.0)
    assert scales.fraction(r, math.sqrt(r.lo * r.hi)) == pytest.approx(0.5)
    assert scales.label(backend.specs["PBA_static"], 112000.0) == "112.00 kPa"
    assert scales.label(backend.specs["Tau_coulomb"], 2e-3) == "2.00 mN·m"


# ---- the page's logic -------------------------------------------------------------------------
def test_a_slider_move_resimulates_and_replaces_the_panels_data(app) -> None:
    before_run = app.run
    before_P = np.array(app.panels.sim.data["P"])
    before_cells = rmse_cells(app)
    spec = app.specs["Psource"]
    app.sliders["Psource"].value = scales.to_position(spec, 1.3e5)  # as the browser does
    assert app.values["Psource"] == pytest.approx(1.3e5)
    assert app.run is not before_run
    assert not np.allclose(app.run.columns["P_sensor"], before_run.columns["P_sensor"])
    expected = sim_columns(app.run, app.backend.P_atm, app.backend.sensed_compartment, True)
    for key, column in expected.items():
        np.testing.assert_array_equal(app.panels.sim.data[key], column)
    assert not np.allclose(app.panels.sim.data["P"], before_P, equal_nan=True)
    assert rmse_cells(app) != before_cells
    assert float(rmse_cells(app)["pressure_kPa"]) == pytest.approx(
        app.run.rmse["pressure_kPa"], rel=5e-3
    )
    assert app.last_update_ms > 0


def test_the_websocket_is_set_to_no_delay_before_it_opens() -> None:
    """Nagle's algorithm held Bokeh's multi-frame messages ~20 ms (benchmarks/bench_tune.py):
    the server's WebSocket handler sets TCP_NODELAY first thing in ``open``, once."""
    calls: list[str] = []

    class Handler:
        def open(self, *args, **kwargs):
            calls.append("open")
            return "opened"

        def set_nodelay(self, value: bool) -> None:
            calls.append(f"nodelay {value}")

    assert websocket_without_delay(Handler) is Handler
    websocket_without_delay(Handler)  # idempotent: one wrapper
    assert Handler().open() == "opened"
    assert calls == ["nodelay True", "open"]
    from panel.io import server as panel_server

    assert websocket_without_delay() is panel_server.WSHandler


def test_a_message_is_queued_whole_and_frees_the_write_lock_before_its_writes_end(
    monkeypatch,
) -> None:
    """Bokeh awaited each frame under the write lock, so Panel found the lock taken and
    retried 10 ms later (benchmarks/probe_tune_timeline.py): every frame of a message is
    queued before the first write completes, in Bokeh's order, and another sender can take
    the lock while the writes are still in flight."""
    import asyncio

    from tornado import locks
    from tornado.websocket import WebSocketHandler

    queued: list[tuple[object, bool]] = []
    pending: list[asyncio.Future] = []

    def write_message(self, frame, binary=False):
        queued.append((frame, binary))
        pending.append(asyncio.get_running_loop().create_future())
        return pending[-1]

    monkeypatch.setattr(WebSocketHandler, "write_message", write_message)

    class Buffer:
        def __init__(self) -> None:
            self.ref = {"id": "b1"}

        def to_bytes(self) -> bytes:
            return b"\x00\x01"

    class Message:
        header_json, metadata_json, content_json = "h", "m", "c"

        def __init__(self) -> None:
            self._buffers = [Buffer()]

    class Handler:
        def __init__(self) -> None:
            self.write_lock = locks.Lock()

        async def send_message(self, message) -> None:  # Bokeh's, replaced
            raise AssertionError("not replaced")

    assert websocket_whole_messages(Handler) is Handler
    assert websocket_whole_messages(Handler) is Handler  # idempotent

    async def scenario() -> None:
        h = Handler()
        sending = asyncio.ensure_future(h.send_message(Message()))
        await asyncio.sleep(0)
        assert queued == [
            ("h", False),
            ("m", False),
            ("c", False),
            ('{"id": "b1"}', False),
            (b"\x00\x01", True),
        ]
        assert not sending.done()  # the writes are still in flight...
        await asyncio.wait_for(h.write_lock.acquire(), 0.1)  # ...and the lock is free
        h.write_lock.release()
        for f in pending:
            f.set_result(None)
        await asyncio.wait_for(sending, 1.0)

    asyncio.run(scenario())
    from panel.io import server as panel_server

    assert websocket_whole_messages() is panel_server.WSHandler


def test_a_slider_move_from_the_page_does_not_mark_the_page_busy(app) -> None:
    """Panel's busy counter is for callbacks that keep the user waiting: a move arriving
    from the browser re-simulates without flipping ``pn.state.busy``."""
    flips: list[bool] = []
    watcher = pn.state.param.watch(lambda event: flips.append(event.new), "busy")
    try:
        slider = app.sliders["Psource"]
        before = app.run
        a, b = slider.start, slider.end
        slider._process_events({"value": a + 0.3 * (b - a)})  # as Panel applies a page's move
    finally:
        pn.state.param.unwatch(watcher)
    assert app.run is not before  # the move re-simulated...
    assert flips == []  # ...without the page being marked busy


def test_a_log_slider_moves_its_value_by_decades(app) -> None:
    app.sliders["Rsource"].value = math.log10(1.1e8)
    assert app.values["Rsource"] == pytest.approx(1.1e8)


def test_the_load_line_follows_psource_and_rsource(app) -> None:
    app.set_values(Psource=1.3e5, Rsource=1e8)
    x, y = (np.asarray(app.panels.load_line.data[k]) for k in ("x", "y"))
    slope_kpa_per_lpm = np.diff(y)[0] / np.diff(x)[0]
    assert slope_kpa_per_lpm == pytest.approx(-1e8 * 1e-3 / 60.0 * 1e-3, rel=1e-9)
    intercept = y[0] - slope_kpa_per_lpm * x[0]
    assert intercept == pytest.approx((1.3e5 - app.backend.P_atm) * 1e-3)


def test_nuisance_sliders_remap_the_data(app) -> None:
    flow = np.array(app.panels.data.data["flow"])
    P = np.array(app.panels.data.data["P"])
    app.set_values(flow_gain=2.0 * app.values["flow_gain"], P_offset=app.values["P_offset"] + 500)
    np.testing.assert_allclose(app.panels.data.data["flow"], flow / 2.0)
    np.testing.assert_allclose(app.panels.data.data["P"], P - 0.5)


def test_reset_returns_to_the_start(app) -> None:
    start_cells = rmse_cells(app)
    app.set_values(Psource=1.3e5, Kdrag=3.0, L_offset=-0.01)
    assert rmse_cells(app) != start_cells
    app.reset()
    assert app.values == app.backend.start_values
    assert app.run.rmse == app.start_run.rmse
    assert rmse_cells(app) == start_cells
    assert app.sliders["Kdrag"].value == pytest.approx(app.backend.start_values["Kdrag"])


def test_best_offsets_lower_the_cost(app) -> None:
    app.set_values(P_offset=3000.0, L_offset=0.03, flow_gain=2.0)
    worse = app.run.cost
    app.best_offsets()
    assert app.run.cost < worse
    assert app.values["P_offset"] != 3000.0


def test_unknown_slider_is_an_error(app) -> None:
    with pytest.raises(EtidError, match="no slider"):
        app.set_values(Patm=1e5)


# ---- save and load ----------------------------------------------------------------------------
def test_save_writes_a_set_that_params_loads_back(tmp_path: Path, app) -> None:
    app.set_values(Psource=1.234e5, threshold_taper=2500.0, P_offset=-700.0)
    path = app.save(tmp_path / "tuned.toml")
    assert path is not None and path.is_file()
    assert "wrote" in app.status.object
    again = open_backend(trial="demo", params=str(path))
    assert again.start_values == pytest.approx(app.values, rel=1e-12)
    assert again.model_options == app.backend.model_options
    # the same file through the CLI's parameter-set loader
    assert parameter_set(str(path))["Psource"] == pytest.approx(1.234e5)


def test_save_refuses_a_bad_file_name(tmp_path: Path, app) -> None:
    assert app.save(tmp_path / "tuned.csv") is None
    assert "expected a .toml or .json" in app.status.object
    assert not (tmp_path / "tuned.csv").exists()


# ---- the seed's §5 steps ----------------------------------------------------------------------
def test_the_steps_are_the_seeds_words() -> None:
    if not SEED.is_file():
        pytest.skip(f"seed document not found at {SEED}")
    text = " ".join(SEED.read_text().split())
    for step in STEPS:
        assert step.title in text
        assert f"Data Focus: {step.focus}" in text or step.number == 5
        assert step.procedure in text


def test_guide_sequence_done_skip_back_restart() -> None:
    g = Guide()
    assert g.current.number == 1 and g.panel == "phase" and g.sliders == ("Psource", "Rsource")
    g.done().skip()
    assert g.status[:2] == [DONE, SKIPPED] and g.current.number == 3
    g.back()
    assert g.current.number == 2 and g.status[1] == SKIPPED
    g.done().done().done().done()
    assert g.finished and g.current is None and g.panel is None and g.sliders == ()
    g.done()  # at the end, nothing moves
    assert g.index == len(STEPS)
    g.restart()
    assert g.index == 0 and g.status == [TODO] * len(STEPS)
    with pytest.raises(ValueError):
        g.go(len(STEPS) + 1)


def test_each_step_highlights_its_panel_and_sliders(app) -> None:
    seen = []
    for step in STEPS:
        assert app.guide.current == step or app.guide.current.number == step.number
        panel = app.panels.highlighted
        assert panel == step.panel
        for key, fig in app.panels.figures.items():
            assert (fig.outline_line_color == HIGHLIGHT_COLOR) == (key == step.panel)
        lit = {n for n, row in app.slider_rows.items() if row.styles["background"] != "transparent"}
        assert lit == {n for n in step.sliders if n in app.specs}
        assert step.title in app.guide_pane.object
        seen.append(step.number)
        app.skip_button.clicks += 1  # the page's Skip button
    assert seen == [1, 2, 3, 4, 5]
    assert app.guide.finished and app.panels.highlighted is None
    assert all(s == SKIPPED for s in app.guide.status)
    app.restart_button.clicks += 1
    assert app.guide.index == 0 and app.panels.highlighted == "phase"


# ---- identification intervals ----------------------------------------------------------------
def test_read_intervals_is_defensive(tmp_path: Path) -> None:
    assert read_intervals(None) == {}
    assert read_intervals(tmp_path / "absent.json") == {}
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert read_intervals(bad) == {}
    bad.write_text(json.dumps({"parameters": "no list"}))
    assert read_intervals(bad) == {}
    good = tmp_path / "demo.identify.json"
    good.write_text(
        json.dumps(
            {
                "parameters": [
                    {"name": "Psource", "value": 1.2e5, "ci95": [1.19e5, 1.21e5]},
                    {"name": "Kdrag", "value": 0.8, "ci95": [0.5, None]},
                    {"name": "nonsense", "value": 1.0, "ci95": [0, 2]},
                    {"name": "Lmax", "value": "x", "ci95": [0.5, 0.6]},
                    {"name": "Rsource", "value": 1e8, "ci95": [2e8, 1e8]},
                    {"name": "PBA_static", "value": 1.1e5},
                ]
            }
        )
    )
    assert read_intervals(good) == {
        "Psource": (1.2e5, 1.19e5, 1.21e5),
        "Kdrag": (0.8, 0.5, math.inf),
    }


def test_intervals_are_drawn_on_their_sliders(tmp_path: Path) -> None:
    path = tmp_path / "demo.identify.json"
    path.write_text(
        json.dumps({"parameters": [{"name": "Psource", "value": 1.2e5, "ci95": [1.19e5, 1.21e5]}]})
    )
    app = TuneApp(open_backend(trial="demo", identify=str(path)), auto_poll=False)
    rows = {n: [type(o).__name__ for o in row.objects] for n, row in app.slider_rows.items()}
    assert rows["Psource"] == ["LiveSlider", "HTML"]
    assert all(len(objs) == 1 for n, objs in rows.items() if n != "Psource")
    bar = app.slider_rows["Psource"].objects[1].object
    a, b = (100 * scales.fraction(app.specs["Psource"], x) for x in (1.19e5, 1.21e5))
    assert f"left:{a:.2f}%" in bar and f"width:{b - a:.2f}%" in bar
    assert "119.00 kPa" in bar and "121.00 kPa" in bar
    # no file, nothing drawn
    plain = TuneApp(open_backend(trial="demo", identify=str(tmp_path / "none.json")))
    assert all(len(row.objects) == 1 for row in plain.slider_rows.values())


# ---- fit from here ----------------------------------------------------------------------------
@pytest.mark.parametrize("kind", [FIT_POLISH, FIT_LOCAL])
def test_fit_from_here_moves_the_sliders_to_its_result(app, kind: str) -> None:
    app.set_values(Psource=1.25e5, PBA_static=1.13e5, Kdrag=2.0)
    before = dict(app.values)
    cost_before = app.run.cost
    job = app.start_fit(kind)
    assert job is not None and app.fit_button.disabled and not app.stop_button.disabled
    assert app.start_fit(kind) is job  # one fit at a time
    assert job.spec.values == before  # from here
    if kind == FIT_LOCAL:
        assert job.spec.options.n_screen == 0 and job.spec.start["Psource"] == 1.25e5
    state = RUNNING
    for _ in range(1200):
        state = app.poll_fit()
        if state != RUNNING:
            break
        job.wait(0.1)
    assert state == FINISHED, job.error
    assert len(job.lines) >= 3  # progress lines reached the page
    assert job.lines[-1] in app.fit_log.object
    fitted = job.result["values"]
    assert set(fitted) == set(app.specs)
    for name, value in fitted.items():
        assert app.values[name] == pytest.approx(value, rel=1e-9)
        assert app.sliders[name].value == pytest.approx(
            scales.to_position(app.specs[name], value), rel=1e-9, abs=1e-12
        )
    assert app.values != before
    assert app.run.cost < cost_before
    assert "fit finished" in app.status.object and not app.fit_button.disabled


def test_a_fit_can_be_stopped(app) -> None:
    before = dict(app.values)
    job = app.start_fit(FIT_FULL)
    app.stop_fit()
    assert job.state == STOPPED and app.values == before
    assert job._process.poll() is not None  # the worker is gone
    assert "stopped" in app.status.object and not app.fit_button.disabled
    # a page that closes ends its fit too
    job = app.start_fit(FIT_FULL)
    app.end()
    assert job.state == STOPPED and job._process.poll() is not None


# ---- CLI and notebook ------------------------------------------------------------------------
def test_cli_registers_tune(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["tune", "--help"]) == 0
    out = capsys.readouterr().out
    for option in ("--trial", "--data", "--rig", "--params", "--fit", "--port", "--no-browser"):
        assert option in out


def test_cli_bad_input_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["tune", "--trial", "no_such_trial", "--no-browser"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "no_such_trial" in err
    code = main(["tune", "--trial", "demo", "--port", "70000", "--no-browser"])
    assert code == 2 and "--port" in capsys.readouterr().err


def test_cli_serves_the_page(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    import etid.tune.app

    calls = []
    monkeypatch.setattr(etid.tune.app, "serve", lambda backend, **kw: calls.append((backend, kw)))
    assert main(["tune", "--trial", "demo", "--no-browser", "--port", "5123"]) == 0
    ((backend, kw),) = calls
    assert backend.trial_id == "demo" and kw == {"port": 5123, "show": False}
    assert "http://127.0.0.1:5123/" in capsys.readouterr().out


def test_the_page_displays_in_a_notebook(app) -> None:
    import panel as pn

    pn.extension()
    bundle = app._repr_mimebundle_()
    data = bundle[0] if isinstance(bundle, tuple) else bundle
    assert any("holoviews_exec" in k or k == "text/html" for k in data)


# ---- starts from the lab's data: a saved fit, a user's file -------------------------------------
REPO = Path(__file__).resolve().parents[2]


@pytest.mark.data
def test_a_saved_fit_reproduces_its_recorded_rmse(data_dir: Path) -> None:
    path = REPO / "fits" / "tube1_t4.json"
    fit = load_fit(path)
    backend = open_backend(fit=str(path), data_dir=str(data_dir))
    assert backend.free == tuple(fit.free)
    nuisance = {n: fit.nuisance[n] for n in backend.nuisance}
    assert backend.start_values == pytest.approx(
        {**{n: fit.parameters[n] for n in fit.free}, **nuisance}, rel=1e-12
    )
    run = backend.simulate(backend.start_values)
    recorded = fit.rmse["exact"].as_dict()
    for s in ("pressure_kPa", "flow_Lmin", "length_mm"):  # the speed's scoring may be newer
        assert run.rmse[s] == pytest.approx(recorded[s], rel=1e-9), s


@pytest.mark.data
def test_a_users_recording_with_a_rig(tmp_path: Path, data_dir: Path) -> None:
    import shutil

    src = load_trial("tube1_t4", data_dir).path
    mine = tmp_path / "my_run.csv"
    shutil.copyfile(src, mine)
    backend = open_backend(data=str(mine), rig=str(REPO / "experiments" / "rig.toml"))
    assert backend.trial_id.startswith("user-my_run-")  # never a manifest id
    assert "registry" in backend.start_label  # no hand-tuned set for a user's file
    assert backend.base["Vhousing"] == pytest.approx(1.26e-3)  # the rig's known value
    app = TuneApp(backend, auto_poll=False)
    cells = rmse_cells(app)
    app.set_values(Psource=1.3e5)
    assert rmse_cells(app) != cells
