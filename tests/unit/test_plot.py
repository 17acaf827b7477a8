"""Every figure kind, rendered: the six panels (``plot``, ``simulate --plot``), a saved fit's
figure (``fits/*.png``), the fills and the flow-gain figures. Checked: axis labels and units,
limits (the initial flow spike does not set the flow range, the time axis is the data's),
values in plot units, residuals, the thresholds' styles, no axis drawn from rounding noise,
legends off the data, units on the annotations, and atomic saving."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure
from matplotlib.text import Annotation

from etid.constants import (
    FLOW,
    L_DOT_REEL,
    L_REEL,
    M3_S_PER_LPM,
    P_GAUGE,
    THETA_REEL,
    TIP,
    T,
)
from etid.errors import EtidError
from etid.model import sensors
from etid.parameter_sets import parameter_set
from etid.report.figures.six_panel import (
    FLOW_TRANSIENT_S,
    MODE_LABELS,
    save_figure,
    six_panel,
)
from etid.report.figures.style import SIM_COLOR, eng, robust_range
from etid.simulate import simulate

GAIN = 0.1
NUISANCE = {"flow_gain": GAIN, "P_offset": 800.0, "L_offset": -0.02, "t_start": 0.25}
SIM_LABEL = "exact simulation"
LPM = 1.0 / M3_S_PER_LPM


@dataclass(frozen=True)
class FakeInfo:
    campaign: str


@dataclass(frozen=True)
class FakeTrial:
    id: str
    data: pd.DataFrame
    info: FakeInfo


def fake_trial(sim: pd.DataFrame, P_atm: float, nuisance=NUISANCE, campaign="2024-05"):
    """What the rig would have logged for ``sim`` (flow logged at gain 0.1), plus noise."""
    rng = np.random.default_rng(7)
    m = sensors.measured(sim, nuisance, P_atm)
    n = len(m)
    data = pd.DataFrame(
        {
            T: m[T].to_numpy(),
            P_GAUGE: m[P_GAUGE].to_numpy() + rng.normal(0, 50.0, n),
            FLOW: m[FLOW].to_numpy() * (1 + rng.normal(0, 0.01, n)),
            L_REEL: m[L_REEL].to_numpy() + rng.normal(0, 5e-4, n),
            L_DOT_REEL: sim["L_dot"].to_numpy() + rng.normal(0, 2e-3, n),
            TIP: np.full(n, np.nan),
            THETA_REEL: sim["theta"].to_numpy(),
        }
    )
    return FakeTrial(id="fake_t1", data=data, info=FakeInfo(campaign=campaign))


def line(ax, label: str):
    found = [ln for ln in ax.get_lines() if ln.get_label() == label]
    assert found, f"no line {label!r} in {[ln.get_label() for ln in ax.get_lines()]}"
    return found[0]


def labels_of(ax) -> list[str]:
    return [str(ln.get_label()) for ln in ax.get_lines()]


def legend_texts(ax) -> list[str]:
    leg = ax.get_legend()
    return [t.get_text() for t in leg.get_texts()] if leg is not None else []


def strip(fig: Figure, unit: str):
    (ax,) = [a for a in fig.axes if a.get_ylabel() == f"data − model\n[{unit}]"]
    return ax


@pytest.fixture(scope="module")
def baseline():
    ps = parameter_set("baseline")
    return ps, simulate(ps, t_end=4.0)


@pytest.fixture(scope="module")
def demo():
    ps = parameter_set("demo")  # two compartments, supply-line split
    return ps, simulate(ps, t_end=3.0)


@pytest.fixture(scope="module")
def figure(baseline):
    ps, sim = baseline
    trial = fake_trial(sim, ps["Patm"])
    fig, axes = six_panel(sim, trial, ps, NUISANCE)
    fig.draw_without_rendering()
    return ps, sim, trial, fig, axes


# ---- the six panels ----------------------------------------------------------------------------
def test_layout_axis_labels_and_title(figure):
    _, _, _, fig, axes = figure
    assert isinstance(fig, Figure) and axes.shape == (3, 2)
    assert axes[0, 0].get_xlabel() == "source flow [L/min]"
    assert axes[0, 0].get_ylabel() == "pressure [kPa gauge]"
    assert axes[0, 1].get_ylabel() == "source flow [L/min]"
    assert axes[1, 0].get_ylabel() == "pressure [kPa gauge]"
    assert axes[1, 1].get_ylabel() == "everted length [mm]"
    assert axes[2, 0].get_ylabel() == "volume [L]"
    assert axes[2, 1].get_ylabel() == "growth speed [mm/s]"
    # data time, "t [s]", beneath each column (the panels above a residual strip have none)
    for ax in (axes[2, 0], axes[2, 1], strip(fig, "kPa"), strip(fig, "L/min"), strip(fig, "mm")):
        assert ax.get_xlabel() == "t [s]"
    assert not any("model t" in a.get_xlabel() for a in fig.axes)
    # short title: trial · set · RMSE with units
    title = fig.get_suptitle()
    assert title.startswith("fake_t1 · baseline · RMSE ") and "kPa" in title and "mm" in title
    assert len(title) < 80


def test_time_axis_spans_model_and_data(figure):
    _, sim, _, _, axes = figure
    lo, hi = axes[1, 0].get_xlim()
    assert lo == pytest.approx(0.0) and hi == pytest.approx(sim["t"].iloc[-1] + 0.25)
    for ax in axes.flat[1:]:
        assert ax.get_xlim() == (lo, hi)


def test_values_in_plot_units(figure):
    ps, sim, trial, _, axes = figure
    P_atm, d = ps["Patm"], trial.data
    p = line(axes[1, 0], SIM_LABEL)
    np.testing.assert_allclose(p.get_xdata(), sim["t"] + NUISANCE["t_start"])
    np.testing.assert_allclose(p.get_ydata(), (sim["P_sensor"] - P_atm) / 1e3)
    np.testing.assert_allclose(line(axes[0, 1], SIM_LABEL).get_ydata(), sim["f_source"] * LPM)
    np.testing.assert_allclose(line(axes[1, 1], SIM_LABEL).get_ydata(), sim["L"] * 1e3)
    np.testing.assert_allclose(line(axes[2, 1], SIM_LABEL).get_ydata(), sim["L_dot"] * 1e3)
    label = "data (fake_t1)"
    np.testing.assert_allclose(line(axes[0, 1], label).get_xdata(), d[T])
    np.testing.assert_allclose(line(axes[0, 1], label).get_ydata(), d[FLOW] / GAIN * LPM)
    np.testing.assert_allclose(
        line(axes[1, 0], label).get_ydata(), (d[P_GAUGE] - NUISANCE["P_offset"]) / 1e3
    )
    np.testing.assert_allclose(
        line(axes[1, 1], label).get_ydata(), (d[L_REEL] - NUISANCE["L_offset"]) * 1e3
    )
    pf = line(axes[0, 0], SIM_LABEL)
    np.testing.assert_allclose(pf.get_xdata(), sim["f_source"] * LPM)
    # the conventions that map data to model units are stated, with units
    texts = legend_texts(axes[0, 1]) + legend_texts(axes[1, 0]) + legend_texts(axes[1, 1])
    assert "data: logged ÷ flow gain 0.1" in texts
    assert "data: logged − P_offset (0.80 kPa)" in texts
    assert "data: reel length − L_offset (−20.0 mm)" in texts


def test_flow_range_ignores_the_start_spike(demo):
    """Two compartments: the supply line charges in milliseconds, a flow spike no sensor sees
    (the data are read through a 0.1 s lag here, as the rig's sensor reads them)."""
    ps, sim = demo
    trial = fake_trial(sim, ps["Patm"])
    dt = float(sim["t"].iloc[1] - sim["t"].iloc[0])
    lagged = sensors.lagged(trial.data[FLOW].to_numpy(), dt, 0.1, 0.0)
    trial = FakeTrial(trial.id, trial.data.assign(**{FLOW: lagged}), trial.info)
    _fig, axes = six_panel(sim, trial, ps, NUISANCE)
    ax = axes[0, 1]
    lo, hi = ax.get_ylim()
    f = sim["f_source"].to_numpy() * LPM
    after = f[sim["t"].to_numpy() > FLOW_TRANSIENT_S]
    data = lagged / GAIN * LPM
    assert f.max() > 1.5 * max(after.max(), data.max())  # the spike this test is about
    assert max(after.max(), data.max()) < hi < f.max()  # everything else is in range
    assert lo <= 0.0
    (marker,) = [t for t in legend_texts(ax) if t.startswith("off scale")]
    assert f"{f.max():.3g} L/min" in marker
    assert axes[0, 0].get_xlim() == pytest.approx((lo, hi))  # the phase plot's flow axis too
    assert "model start transient off scale" in legend_texts(axes[0, 0])
    np.testing.assert_allclose(line(ax, SIM_LABEL).get_ydata(), f)  # drawn, only cut


def test_residual_strips(figure):
    ps, sim, trial, fig, _ = figure
    d = trial.data
    t_model = sim["t"].to_numpy()
    for unit, col, model_col, scale in (
        ("kPa", P_GAUGE, "P_sensor", 1e-3),
        ("L/min", FLOW, "f_source", LPM / GAIN),
        ("mm", L_REEL, "L", 1e3),
    ):
        ax = strip(fig, unit)
        res = line(ax, f"{SIM_LABEL}: data − model")
        t = np.asarray(res.get_xdata())
        model = sensors.measured(sim, NUISANCE, ps["Patm"])
        expected = d[col].to_numpy() - np.interp(t, t_model + 0.25, model[col].to_numpy())
        np.testing.assert_allclose(res.get_ydata(), expected[: len(t)] * scale, atol=1e-9)
        lo, hi = ax.get_ylim()
        assert lo == pytest.approx(-hi) and hi > 0  # symmetric about zero
        assert model_col in sim.columns


def test_thresholds_distinguishable(figure):
    ps, sim, _, _, axes = figure
    ba = line(axes[1, 0], "P_breakaway: starts growing above")
    st = line(axes[1, 0], "P_stuck: stops below")
    assert ba.get_color() != st.get_color() and ba.get_linestyle() != st.get_linestyle()
    np.testing.assert_allclose(ba.get_ydata(), (sim["P_breakaway"] - ps["Patm"]) / 1e3)
    np.testing.assert_allclose(st.get_ydata(), (sim["P_stuck"] - ps["Patm"]) / 1e3)
    assert {"P_breakaway: starts growing above", "P_stuck: stops below"} <= set(
        legend_texts(axes[1, 0])
    )


def test_threshold_far_outside_is_named_not_scaled(baseline):
    """A fit may put P_stuck far below atmosphere (it then never stops): the pressures keep
    the axis, and the threshold's legend entry says where it is."""
    ps, sim = baseline
    far = sim.assign(P_stuck=ps["Patm"] - 32_000.0)
    _, axes = six_panel(far, fake_trial(sim, ps["Patm"]), ps, NUISANCE)
    lo, _hi = axes[1, 0].get_ylim()
    assert lo > -5.0  # kPa: set by the pressures, not by the threshold at −32 kPa
    assert "P_stuck: stops below (−32.0 kPa, off scale)" in legend_texts(axes[1, 0])
    assert "P_breakaway: starts growing above" in legend_texts(axes[1, 0])
    assert_legends_off_the_data(axes[1, 0].figure)


def test_load_line_is_gauge_like_its_axis(figure):
    ps, _, _, _, axes = figure
    ll = next(ln for ln in axes[0, 0].get_lines() if ln.get_label().startswith("load line: "))
    gauge_kpa = (ps["Psource"] - ps["Patm"]) / 1e3
    assert f"Psource − Patm = {gauge_kpa:.1f} kPa" in ll.get_label()
    assert eng(ps["Rsource"], "Pa·s/m³") in ll.get_label()
    x, y = np.asarray(ll.get_xdata()), np.asarray(ll.get_ydata())
    np.testing.assert_allclose(y, gauge_kpa - ps["Rsource"] * M3_S_PER_LPM / 1e3 * x, atol=1e-9)
    np.testing.assert_allclose((x[0], x[-1]), axes[0, 0].get_xlim())


def test_modes_are_shaded_bands(figure):
    _, sim, _, fig, axes = figure
    assert not [a for a in fig.axes if a.get_ylabel() == "mode"]  # no mode axis any more
    mode = sim["mode"].to_numpy()
    runs = 1 + int(np.count_nonzero(np.diff(mode)))
    bands = [p for p in axes[2, 0].patches if p.get_alpha() is not None]
    assert len(bands) == runs
    for m in np.unique(mode):
        assert f"mode {MODE_LABELS[int(m)]}" in legend_texts(axes[2, 0])


def assert_legends_off_the_data(fig: Figure) -> None:
    """Every axes legend sits above its axes, inside the figure, no wider than the axes."""
    fig.draw_without_rendering()
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is None:
            continue
        box, frame = leg.get_window_extent(), ax.get_window_extent()
        assert box.y0 >= frame.y1 - 1.0, ax.get_ylabel()  # above the axes, not on it
        assert box.x1 <= fig.bbox.x1 + 1.0  # inside the figure
        assert box.width <= frame.width + 1.0, ax.get_ylabel()  # never squeezes its axes


def test_legends_are_off_the_data(figure):
    *_, fig, _ = figure
    assert_legends_off_the_data(fig)
    assert fig.legends and {"data (fake_t1)", SIM_LABEL} <= {
        t.get_text() for t in fig.legends[0].get_texts()
    }


def test_direction_arrows_follow_time(baseline):
    ps, full = baseline
    sim = full.loc[full["t"] < 2.2].reset_index(drop=True)
    _fig, axes = six_panel(sim, fake_trial(sim, ps["Patm"]), ps, NUISANCE)
    ax = axes[0, 0]
    arrows = [a for a in ax.texts if isinstance(a, Annotation) and a.arrow_patch is not None]
    from matplotlib.colors import to_rgb

    ours = [a for a in arrows if a.arrow_patch.get_edgecolor()[:3] == to_rgb(SIM_COLOR)]
    assert len(ours) >= 1 and len(arrows) > len(ours)  # data has arrows too
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    u = (sim["f_source"].to_numpy() * LPM - x0) / (x1 - x0)
    v = ((sim["P_sensor"].to_numpy() - ps["Patm"]) / 1e3 - y0) / (y1 - y0)
    for a in ours:
        head, tail = np.asarray(a.xy), np.asarray(a.xyann)
        assert 0.005 < np.hypot(*(head - tail)) < 0.05
        assert np.argmin(np.hypot(u - head[0], v - head[1])) > np.argmin(
            np.hypot(u - tail[0], v - tail[1])
        )


def test_two_compartments(demo):
    ps, sim = demo
    fig, axes = six_panel(sim, None, ps)
    p1 = line(axes[1, 0], "P_C1, supply line (not sensed)")
    np.testing.assert_allclose(p1.get_ydata(), (sim["P_C1"] - ps["Patm"]) / 1e3)
    texts = legend_texts(axes[2, 0])
    assert "V_C2 (housing + tube)" in texts and "V_C1 (supply line)" in texts
    assert fig.get_suptitle() == "demo"  # no data: no RMSE


def test_rounding_noise_is_not_drawn(baseline):
    """tube1_t2's crumple length is ~1e-14 m: no axis for it; a real one gets its own."""
    ps, sim = baseline
    noisy = sim.assign(Lc=np.linspace(0.0, 7e-14, len(sim)))
    fig, axes = six_panel(noisy, None, ps)
    assert not [a for a in fig.axes if "crumple" in a.get_ylabel()]
    assert "crumple L_c < 0.1 mm throughout" in legend_texts(axes[1, 1])
    assert not [ln for ln in axes[1, 1].get_lines() if "crumple" in ln.get_label()]
    crumpled = sim.assign(Lc=np.linspace(0.0, 2e-3, len(sim)))  # 2 mm against ~350 mm
    fig, axes = six_panel(crumpled, None, ps)
    (twin,) = [a for a in fig.axes if a.get_ylabel() == "crumple length L_c [mm]"]
    np.testing.assert_allclose(twin.get_lines()[0].get_ydata(), crumpled["Lc"] * 1e3)
    # one compartment: the unsensed pressure equals the sensed one, no second line
    one = sim.assign(P_C2=sim["P_sensor"] + 1e-9)
    _, axes = six_panel(one.assign(P_C1=one["P_sensor"]), None, ps)
    assert not [lbl for lbl in labels_of(axes[1, 0]) if "not sensed" in lbl]


def test_extra_sims_and_their_residuals(baseline):
    ps, sim = baseline
    other = simulate(ps.with_values(PBA_static=118000.0), t_end=4.0)
    trial = fake_trial(sim, ps["Patm"])
    fig, axes = six_panel(sim, trial, ps, NUISANCE, extra_sims=[("reference", other)])
    for ax in (axes[0, 0], axes[0, 1], axes[1, 0], axes[1, 1], axes[2, 1]):
        assert "reference" in labels_of(ax) and SIM_LABEL in labels_of(ax)
    assert line(axes[1, 0], "reference").get_color() != line(axes[1, 0], SIM_LABEL).get_color()
    assert "reference: data − model" in labels_of(strip(fig, "kPa"))
    assert "reference" in {t.get_text() for t in fig.legends[0].get_texts()}


def test_sim_only_data_only_and_nothing(baseline):
    ps, sim = baseline
    fig, axes = six_panel(sim, None, ps)
    assert not any(lbl.startswith("data") for ax in axes.flat for lbl in labels_of(ax))
    assert not [a for a in fig.axes if a.get_ylabel().startswith("data − model")]
    fig, axes = six_panel(None, fake_trial(sim, ps["Patm"]), ps, NUISANCE)
    assert "data (fake_t1)" in labels_of(axes[1, 0]) and SIM_LABEL not in labels_of(axes[1, 0])
    assert any(lbl.startswith("load line: ") for lbl in labels_of(axes[0, 0]))
    with pytest.raises(EtidError, match="nothing to plot"):
        six_panel(None, None)


def test_default_nuisance_follows_campaign(baseline):
    ps, sim = baseline
    _, axes = six_panel(sim, fake_trial(sim, ps["Patm"], nuisance={"flow_gain": GAIN}), ps)
    assert "data: logged ÷ flow gain 0.1" in legend_texts(axes[0, 1])
    july = fake_trial(sim, ps["Patm"], nuisance={"flow_gain": 1.0}, campaign="2024-07-23")
    _, axes = six_panel(None, july, ps)
    assert "data: logged ÷ flow gain 1" in legend_texts(axes[0, 1])


def test_t_max_crops(baseline):
    ps, sim = baseline
    _fig, axes = six_panel(sim, fake_trial(sim, ps["Patm"]), ps, NUISANCE, t_max=2.0)
    for ax in (axes[0, 1], axes[1, 0], axes[2, 1]):
        for ln in ax.get_lines():
            if len(ln.get_xdata()) > 2:
                assert np.max(ln.get_xdata()) <= 2.0
    assert axes[1, 0].get_xlim()[1] == pytest.approx(2.0)


def test_inputs_not_mutated_and_bad_columns(baseline):
    ps, sim = baseline
    trial = fake_trial(sim, ps["Patm"])
    sim_before, data_before, nu = sim.copy(), trial.data.copy(), dict(NUISANCE)
    six_panel(sim, trial, ps, nu, t_max=3.0, extra_sims=[("again", sim)])
    pd.testing.assert_frame_equal(sim, sim_before)
    pd.testing.assert_frame_equal(trial.data, data_before)
    assert nu == NUISANCE
    with pytest.raises(EtidError, match="lacks columns"):
        six_panel(sim.drop(columns=["P_sensor"]), None, ps)
    broken = FakeTrial(id="x", data=trial.data.drop(columns=[FLOW]), info=trial.info)
    with pytest.raises(EtidError, match="lacks columns"):
        six_panel(None, broken, ps)


def test_save_figure_atomic(figure, tmp_path: Path):
    *_, fig, _ = figure
    paths = save_figure(fig, tmp_path / "out" / "fig_a")
    assert paths == [tmp_path / "out" / "fig_a.png", tmp_path / "out" / "fig_a.svg"]
    png, svg = paths
    assert png.read_bytes().startswith(b"\x89PNG\r\n\x1a\n") and png.stat().st_size > 10_000
    assert b"<svg" in svg.read_bytes()[:1000]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["fig_a.png", "fig_a.svg"]
    (pdf,) = save_figure(fig, tmp_path / "fig_b", formats=(".PDF",))
    assert pdf.name == "fig_b.pdf" and pdf.read_bytes().startswith(b"%PDF")


# ---- formatting --------------------------------------------------------------------------------
def test_engineering_notation_carries_units():
    assert eng(8.73e6, "Pa·s/m³") == "8.73×10⁶ Pa·s/m³"
    assert eng(1.22e8, "Pa·s/m³") == "122×10⁶ Pa·s/m³"
    assert eng(-3.06e6, "Pa·s/m³") == "−3.06×10⁶ Pa·s/m³"
    assert eng(1.32e-9, "m³/(s·Pa)") == "1.32×10⁻⁹ m³/(s·Pa)"
    assert eng(999.96e3, "Pa") == "1×10⁶ Pa"
    assert eng(5.63, "kPa") == "5.63 kPa"
    assert robust_range([np.array([0.0, 10.0]), np.array([np.nan])]) == pytest.approx((-0.6, 10.6))
    assert robust_range([np.array([np.nan])]) is None


# ---- the other figure kinds (lab data) ---------------------------------------------------------
@pytest.mark.data
def test_fit_figure(data_dir: Path, tmp_path: Path):
    """fits/tube1_t2.json: the figure the README's first command writes."""
    from etid.fitting.result import FitResult
    from etid.paths import PROJECT_ROOT
    from etid.report.figures.fit import fit_figure, fit_panels
    from etid.trials import load_trial

    res = FitResult.load(PROJECT_ROOT / "fits" / "tube1_t2.json")
    trial = load_trial("tube1_t2", data_dir)
    fig = fit_panels(res, trial, data_dir)
    title = fig.get_suptitle()
    r = res.rmse["exact"]
    assert title == (
        f"tube1_t2 · etid fit, two compartments · RMSE {r.pressure_kPa:.2f} kPa, "
        f"{r.flow_Lmin:.2f} L/min, {r.length_mm:.1f} mm"
    )
    axes = list(fig.axes)
    flow_ax = next(a for a in axes if a.get_ylabel() == "source flow [L/min]")
    hand = next(ln for ln in flow_ax.get_lines() if ln.get_label().startswith("hand-tuned"))
    assert "RMSE" in hand.get_label() and "kPa" in hand.get_label()
    assert np.max(hand.get_ydata()) > flow_ax.get_ylim()[1]  # its start spike is off scale
    length_ax = next(a for a in axes if a.get_ylabel() == "everted length [mm]")
    assert "crumple L_c < 0.1 mm throughout" in legend_texts(length_ax)  # its 1e-14 crumple
    assert not [a for a in axes if "crumple" in a.get_ylabel()]
    assert length_ax.get_xlim()[1] == pytest.approx(res.window_s[1])
    assert_legends_off_the_data(fig)
    (png,) = fit_figure(res, trial, tmp_path / "fit", data_dir)
    assert png.stat().st_size > 50_000


@pytest.mark.data
def test_fit_figure_to_the_end_of_the_recording(data_dir: Path):
    """tube2_t1 runs 16 s, its fit 8 s: `etid plot --fit --t-end 16.5` shows the prediction."""
    from etid.fitting.result import FitResult
    from etid.paths import PROJECT_ROOT
    from etid.report.figures.fit import fit_panels
    from etid.trials import load_trial

    res = FitResult.load(PROJECT_ROOT / "fits" / "tube2_t1.json")
    trial = load_trial("tube2_t1", data_dir)
    fig = fit_panels(res, trial, data_dir, t_end=trial.t_end_s)
    assert fig.get_suptitle().endswith(f"(fit window to {res.window_s[1]:.1f} s)")
    pressure = next(
        a
        for a in fig.axes
        if a.get_ylabel() == "pressure [kPa gauge]" and a.get_xlabel() != "source flow [L/min]"
    )
    assert pressure.get_xlim()[1] == pytest.approx(trial.t_end_s)
    sim = next(ln for ln in pressure.get_lines() if ln.get_label() == "etid fit (exact simulator)")
    assert np.max(sim.get_xdata()) >= trial.t_end_s - 0.01  # the simulation covers it all
    marks = [ln for ln in pressure.get_lines() if list(ln.get_xdata()) == [res.window_s[1]] * 2]
    assert len(marks) == 1  # the end of the fit window
    assert_legends_off_the_data(fig)


@pytest.mark.data
def test_fills_figure(data_dir: Path, tmp_path: Path):
    from etid.analysis.fills import fit_fill
    from etid.report.figures.fills import fills_panels
    from etid.trials import load_trial

    trial = load_trial("jul23_fill_lo", data_dir)
    ff = fit_fill(trial)
    fig = fills_panels([ff], data_dir=data_dir)
    a, b, c = (ax for ax in fig.axes if ax.get_legend() is not None)
    assert (a.get_xlabel(), a.get_ylabel()) == ("t [s]", "pressure [kPa gauge]")
    assert (b.get_xlabel(), b.get_ylabel()) == ("t [s]", "logged flow [L/min]")
    assert c.get_xlabel() == "logged flow f [L/min]" and c.get_xlim() == (0.0, 21.0)
    assert a.get_xlim()[1] <= 2.7
    texts = legend_texts(a) + legend_texts(b) + legend_texts(c)
    assert f"Rsource = {eng(ff.values['Rsource'], 'Pa·s/m³')}" in texts  # not "Rs 8.73e+06"
    assert f"leak G = {eng(ff.values['G_leak'], 'm³/(s·Pa)')}" in texts
    assert not any("e+0" in t or "e-0" in t for t in texts)
    assert_legends_off_the_data(fig)
    assert fig.subfigs[0].get_suptitle() == "jul23_fill_lo · supply 0.777 psi gauge"


@pytest.mark.data
def test_gain_figure(data_dir: Path, tmp_path: Path):
    from etid.report.figures.gain import cumulative_panel, gain_figure, gain_panels

    table = pd.DataFrame(
        {
            "trial_id": ["tube1_t1", "tube1_t4", "jul23_ev_t3"],
            "campaign": ["2024-05", "2024-05", "2024-07-23"],
            "value": [0.084, 0.087, 1.08],
            "stderr": [0.007, 0.004, 0.014],
            "systematic_low": [0.080, 0.079, 1.05],
            "systematic_high": [0.091, 0.097, 1.16],
            "g_no_leak": [0.090, 0.101, 1.37],
            "leak_G": [5e-10, 5e-10, 1.3e-9],
        }
    )
    fig = gain_panels(table, data_dir=data_dir)
    assert_legends_off_the_data(fig)
    may = next(
        ax
        for ax in fig.axes
        if ax.get_legend() and "author's 0.1 (the ×10 hack)" in legend_texts(ax)
    )
    assert may.get_ylabel() == "g = logged / true source flow"
    assert [t.get_text() for t in may.get_xticklabels()] == ["tube1_t1", "tube1_t4"]
    titles = [sf.get_suptitle() for sf in fig.subfigs]
    assert "May 2024: flow-sensor gain (rig leak G = 500×10⁻¹² m³/(s·Pa))" in titles
    (png,) = gain_figure(table, tmp_path / "gain", data_dir=data_dir)
    assert png.stat().st_size > 50_000
    fig = Figure(layout="constrained")
    ax = cumulative_panel(fig.subplots(), table, "tube1_t4", data_dir)
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("t [s]", "cumulative flow [L, logged units]")
    assert any(t.startswith("g · ∫ true flow dt, g = ") for t in legend_texts(ax))
