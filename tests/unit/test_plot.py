"""The six-panel figure (etid.plot): layout, labels, plotted values in the right units, arrows,
the load line, and atomic saving."""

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
    Mode,
    T,
)
from etid.errors import EtidError
from etid.model import sensors
from etid.parameter_sets import parameter_set
from etid.report.figures.six_panel import MODE_LABELS, SIM_COLOR, save_figure, six_panel
from etid.simulate import simulate

GAIN = 0.1
NUISANCE = {"flow_gain": GAIN, "P_offset": 800.0, "L_offset": -0.02, "t_start": 0.25}
SIM_LABEL = "exact simulation"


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
    fig, axes = six_panel(sim, trial, ps, NUISANCE, title="RMSE P 0.05 kPa")
    return ps, sim, trial, fig, axes


def test_layout_and_axis_labels(figure):
    _, _, _, fig, axes = figure
    assert isinstance(fig, Figure)
    assert axes.shape == (3, 2)
    assert axes[0, 0].get_xlabel() == "source flow [L/min]"
    assert axes[0, 0].get_ylabel() == "pressure [kPa gauge]"
    assert axes[0, 1].get_ylabel().startswith("source flow [L/min]")
    assert "flow gain g = 0.1" in axes[0, 1].get_ylabel()
    assert axes[1, 0].get_ylabel().startswith("pressure [kPa gauge]")
    assert axes[1, 1].get_ylabel() == "length [mm]"
    assert axes[2, 0].get_ylabel() == "volume [L]"
    assert axes[2, 1].get_ylabel() == "growth velocity [mm/s]"
    for ax in (axes[0, 1], axes[1, 0], axes[1, 1], axes[2, 0], axes[2, 1]):
        assert ax.get_xlabel() == "data time [s] (model t + 0.25 s)"
    title = fig.get_suptitle()
    assert "fake_t1" in title and "baseline" in title and "RMSE P 0.05 kPa" in title


def test_load_line(figure):
    ps, _, _, _, axes = figure
    ll = next(ln for ln in axes[0, 0].get_lines() if ln.get_label().startswith("source load"))
    assert ll.get_linestyle() == "--"
    assert "120.7 kPa" in ll.get_label() and "1.00×10⁸" in ll.get_label()
    x, y = np.asarray(ll.get_xdata()), np.asarray(ll.get_ydata())
    intercept = (ps["Psource"] - ps["Patm"]) / 1e3
    slope = -ps["Rsource"] * M3_S_PER_LPM / 1e3  # kPa per L/min
    np.testing.assert_allclose(y, intercept + slope * x, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose((x[0], x[-1]), axes[0, 0].get_xlim())  # over the flow range


def test_sim_values_in_plot_units(figure):
    ps, sim, _, _, axes = figure
    P_atm = ps["Patm"]
    p = line(axes[1, 0], SIM_LABEL)
    assert np.max(p.get_ydata()) == pytest.approx(np.max(sim["P_sensor"] - P_atm) / 1e3)
    np.testing.assert_allclose(p.get_xdata(), sim["t"] + NUISANCE["t_start"])
    np.testing.assert_allclose(line(axes[0, 1], SIM_LABEL).get_ydata(), sim["f_source"] * 6e4)
    np.testing.assert_allclose(line(axes[1, 1], SIM_LABEL).get_ydata(), sim["L"] * 1e3)
    np.testing.assert_allclose(line(axes[2, 1], SIM_LABEL).get_ydata(), sim["L_dot"] * 1e3)
    pf = line(axes[0, 0], SIM_LABEL)
    np.testing.assert_allclose(pf.get_xdata(), sim["f_source"] / M3_S_PER_LPM)
    np.testing.assert_allclose(pf.get_ydata(), (sim["P_sensor"] - P_atm) / 1e3)


def test_data_values_in_model_units(figure):
    ps, sim, trial, _, axes = figure
    d = trial.data
    label = "data (fake_t1)"
    flow = line(axes[0, 1], label)
    np.testing.assert_allclose(flow.get_xdata(), d[T])  # data time as logged
    np.testing.assert_allclose(flow.get_ydata(), d[FLOW] / GAIN / M3_S_PER_LPM)
    # divided by the gain, the logged flow is back on the simulation's scale
    assert np.median(flow.get_ydata()) == pytest.approx(
        np.median(sim["f_source"]) / M3_S_PER_LPM, rel=0.05
    )
    p = line(axes[1, 0], label)
    np.testing.assert_allclose(p.get_ydata(), (d[P_GAUGE] - NUISANCE["P_offset"]) / 1e3)
    assert np.max(p.get_ydata()) == pytest.approx(
        np.max(sim["P_sensor"] - ps["Patm"]) / 1e3, abs=0.3
    )
    length = next(ln for ln in axes[1, 1].get_lines() if ln.get_label().startswith(label))
    np.testing.assert_allclose(length.get_ydata(), (d[L_REEL] - NUISANCE["L_offset"]) * 1e3)
    vel = next(ln for ln in axes[2, 1].get_lines() if ln.get_label().startswith(label))
    np.testing.assert_allclose(vel.get_ydata(), d[L_DOT_REEL] * 1e3)
    pf = line(axes[0, 0], label)
    np.testing.assert_allclose(pf.get_xdata(), d[FLOW] / GAIN / M3_S_PER_LPM)


def test_thresholds_dashed_and_distinct(figure):
    ps, sim, _, _, axes = figure
    ba, st = line(axes[1, 0], "P_breakaway"), line(axes[1, 0], "P_stuck")
    assert ba.get_linestyle() == st.get_linestyle() == "--"
    assert ba.get_color() != st.get_color()
    np.testing.assert_allclose(ba.get_ydata(), (sim["P_breakaway"] - ps["Patm"]) / 1e3)
    np.testing.assert_allclose(st.get_ydata(), (sim["P_stuck"] - ps["Patm"]) / 1e3)


def test_mode_axis_has_mode_names(figure):
    _, sim, _, fig, _axes = figure
    twins = [a for a in fig.axes if a.get_ylabel() == "mode"]
    assert len(twins) == 1
    ax_m = twins[0]
    assert [t.get_text() for t in ax_m.get_yticklabels()] == [MODE_LABELS[int(m)] for m in Mode]
    assert MODE_LABELS[0] == "GROWING+TAUT" and MODE_LABELS[3] == "STUCK+SLACK"
    (steps,) = ax_m.get_lines()
    assert set(np.unique(steps.get_ydata())) == set(np.unique(sim["mode"]).astype(float))


def test_direction_arrows_follow_time(baseline):
    ps, full = baseline
    # before the first burst the phase path is monotone (flow falls, pressure rises), so each
    # arrow end has a unique nearest point on the curve
    sim = full.loc[full["t"] < 2.2].reset_index(drop=True)
    _fig, axes = six_panel(sim, fake_trial(sim, ps["Patm"]), ps, NUISANCE)
    ax = axes[0, 0]
    arrows = [a for a in ax.texts if isinstance(a, Annotation) and a.arrow_patch is not None]
    sim_arrows = [a for a in arrows if a.arrow_patch.get_edgecolor()[:3] == _rgb(SIM_COLOR)]
    assert len(sim_arrows) >= 2 and len(arrows) > len(sim_arrows)  # data has arrows too
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    u = (sim["f_source"].to_numpy() / M3_S_PER_LPM - x0) / (x1 - x0)
    v = ((sim["P_sensor"].to_numpy() - ps["Patm"]) / 1e3 - y0) / (y1 - y0)
    for a in sim_arrows:
        head, tail = np.asarray(a.xy), np.asarray(a.xyann)
        assert 0.005 < np.hypot(*(head - tail)) < 0.05  # short, in axes fractions
        i_head = np.argmin(np.hypot(u - head[0], v - head[1]))
        i_tail = np.argmin(np.hypot(u - tail[0], v - tail[1]))
        assert i_head > i_tail  # pointing forward in time
        assert np.min(np.hypot(u - head[0], v - head[1])) < 0.01  # on the curve


def _rgb(color: str) -> tuple[float, float, float]:
    from matplotlib.colors import to_rgb

    return to_rgb(color)


def test_two_compartment_pressure_and_volumes(demo):
    ps, sim = demo
    fig, axes = six_panel(sim, None, ps)
    p1 = line(axes[1, 0], "P_C1 (supply line)")
    np.testing.assert_allclose(p1.get_ydata(), (sim["P_C1"] - ps["Patm"]) / 1e3)
    assert p1.get_linewidth() < line(axes[1, 0], SIM_LABEL).get_linewidth()
    legend_texts = [t.get_text() for a in fig.axes if a.get_legend() for t in a.get_legend().texts]
    assert "V_C2 (housing + tube)" in legend_texts and "V_C1 (supply line)" in legend_texts
    assert any(np.allclose(ln.get_ydata(), sim["V_C2"] * 1e3) for ln in axes[2, 0].get_lines())
    assert "demo" in fig.get_suptitle()


def test_extra_sims_on_every_panel(baseline):
    ps, sim = baseline
    other = simulate(ps.with_values(PBA_static=118000.0), t_end=4.0)
    trial = fake_trial(sim, ps["Patm"])
    fig, axes = six_panel(sim, trial, ps, NUISANCE, extra_sims=[("reference", other)])
    for ax in (axes[0, 0], axes[0, 1], axes[1, 0], axes[1, 1], axes[2, 1]):
        assert "reference" in labels_of(ax)
        assert SIM_LABEL in labels_of(ax)
    legend_texts = [t.get_text() for a in fig.axes if a.get_legend() for t in a.get_legend().texts]
    assert "reference" in legend_texts  # volumes panel: colour key per trajectory
    # its thresholds differ from the main run's: drawn too
    assert "thresholds (reference)" in labels_of(axes[1, 0])
    ref_line = line(axes[1, 0], "reference")
    assert ref_line.get_color() != line(axes[1, 0], SIM_LABEL).get_color()


def test_sim_only_and_data_only(baseline):
    ps, sim = baseline
    _fig, axes = six_panel(sim, None, ps)
    assert not any(lbl.startswith("data") for ax in axes.flat for lbl in labels_of(ax))
    trial = fake_trial(sim, ps["Patm"])
    _fig, axes = six_panel(None, trial, ps, NUISANCE)
    assert SIM_LABEL not in labels_of(axes[1, 0])
    assert "data (fake_t1)" in labels_of(axes[1, 0])
    assert any(lbl.startswith("source load line") for lbl in labels_of(axes[0, 0]))
    with pytest.raises(EtidError, match="nothing to plot"):
        six_panel(None, None)


def test_default_nuisance_follows_campaign(baseline):
    ps, sim = baseline
    trial = fake_trial(sim, ps["Patm"], nuisance={"flow_gain": GAIN})
    _, axes = six_panel(sim, trial, ps)  # no nuisance: the author's May conventions
    assert "g = 0.1" in axes[0, 1].get_ylabel()
    july = fake_trial(sim, ps["Patm"], nuisance={"flow_gain": 1.0}, campaign="2024-07-23")
    _, axes = six_panel(None, july, ps)
    assert "g = 1" in axes[0, 1].get_ylabel()


def test_plain_mapping_params(baseline):
    ps, sim = baseline
    params = {"Psource": ps["Psource"], "Rsource": ps["Rsource"], "Patm": ps["Patm"]}
    _fig, axes = six_panel(sim, None, params)
    assert any(lbl.startswith("source load line") for lbl in labels_of(axes[0, 0]))
    _fig, axes = six_panel(sim, None, None)  # no parameters: no load line, default Patm
    assert not any(lbl.startswith("source load line") for lbl in labels_of(axes[0, 0]))
    p = line(axes[1, 0], SIM_LABEL)
    assert np.max(p.get_ydata()) == pytest.approx(np.max(sim["P_sensor"] - 101320.0) / 1e3)


def test_t_max_crops(baseline):
    ps, sim = baseline
    trial = fake_trial(sim, ps["Patm"])
    _fig, axes = six_panel(sim, trial, ps, NUISANCE, t_max=2.0)
    for ax in (axes[0, 1], axes[1, 0], axes[2, 1]):
        for ln in ax.get_lines():
            assert np.max(ln.get_xdata()) <= 2.0
    assert axes[1, 0].get_xlim()[1] == pytest.approx(2.0)
    n_phase = len(line(axes[0, 0], SIM_LABEL).get_xdata())
    assert n_phase == int(np.sum(sim["t"] + NUISANCE["t_start"] <= 2.0))


def test_small_crumple_goes_on_a_twin_axis(baseline):
    ps, sim = baseline
    crumpled = sim.assign(Lc=np.linspace(0.0, 2e-3, len(sim)))  # a few mm vs ~350 mm
    fig, axes = six_panel(crumpled, None, ps)
    twins = [a for a in fig.axes if a.get_ylabel() == "crumple length L_c [mm]"]
    assert len(twins) == 1
    (lc,) = twins[0].get_lines()
    np.testing.assert_allclose(lc.get_ydata(), crumpled["Lc"] * 1e3)
    fig, axes = six_panel(sim, None, ps)  # zero crumple: a labelled line on the length axis
    assert "sim crumple L_c (0 throughout)" in labels_of(axes[1, 1])


def test_inputs_not_mutated(baseline):
    ps, sim = baseline
    trial = fake_trial(sim, ps["Patm"])
    sim_before, data_before = sim.copy(), trial.data.copy()
    nu = dict(NUISANCE)
    values_before = dict(ps.values)
    six_panel(sim, trial, ps, nu, t_max=3.0, extra_sims=[("again", sim)])
    pd.testing.assert_frame_equal(sim, sim_before)
    pd.testing.assert_frame_equal(trial.data, data_before)
    assert nu == NUISANCE and dict(ps.values) == values_before


def test_missing_columns_are_reported(baseline):
    ps, sim = baseline
    with pytest.raises(EtidError, match="lacks columns"):
        six_panel(sim.drop(columns=["P_sensor"]), None, ps)
    trial = fake_trial(sim, ps["Patm"])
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
    assert len(fig.axes) >= 6  # not closed unless asked
    (pdf,) = save_figure(fig, tmp_path / "fig_b", formats=(".PDF",))
    assert pdf.name == "fig_b.pdf" and pdf.read_bytes().startswith(b"%PDF")


@pytest.mark.data
def test_hand_tuned_two_compartment_set(data_dir: Path):
    ps = parameter_set("2comp/set1", data_dir)
    sim = simulate(ps, t_end=8.0)
    trial = fake_trial(sim, ps["Patm"], nuisance={"flow_gain": GAIN})
    fig, axes = six_panel(sim, trial, ps, {"flow_gain": GAIN})
    assert "2comp/set1" in fig.get_suptitle()
    assert "P_C1 (supply line)" in labels_of(axes[1, 0])
    flow = line(axes[0, 1], "data (fake_t1)")
    assert 5.0 < np.max(flow.get_ydata()) < 40.0  # L/min after dividing by the gain
