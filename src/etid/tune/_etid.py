"""The tuner's one door into etid: every import of another etid module is in this file.

The rest of :mod:`etid.tune` (the §5 steps, the panels, the app, the CLI wiring) sees etid
through what this adapter exposes, so a move of etid's modules touches this file only:

- :func:`open_backend` loads a trial (``--trial ID`` or ``--data F --rig R``) and a start
  (``--params SET``, ``--fit FILE``, else the trial's hand-tuned set) and returns a
  :class:`Backend`;
- :class:`Backend` holds the trial's data on the fit window, the sliders' specifications
  (:class:`SliderSpec`: the registry's free and nuisance parameters, Table 1 or wide bounds,
  log scale, units), the start values, and runs the exact simulator for given values
  (:meth:`Backend.simulate`: the dense trajectory for the panels and, on the trial's own
  sample times, the per-signal RMSE exactly as ``etid fit`` scores it);
- :meth:`Backend.fit_job` / :func:`run_fit_job` run etid's automatic fit from given values;
- :meth:`Backend.write_parameter_file` writes a set in etid's TOML format (``--params``);
- :func:`read_intervals` reads an identification result's 95 % intervals, if one exists.

Units: SI throughout (pressures absolute in Pa, flow in m³/s, lengths in m, time in s); the
panels convert for display.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from etid.constants import (
    DEMO_TRIAL,
    FLOW,
    L_DOT_REEL,
    L_REEL,
    M3_S_PER_LPM,
    P_GAUGE,
    PRESET_EVTMOD,
    PRESETS,
    ROLE_FREE,
    ROLE_NUISANCE,
    SPLIT_HOUSING,
    SPLIT_SUPPLY_LINE,
    Mode,
    T,
)
from etid.errors import EtidError
from etid.fitting.options import DEFAULT_FREE, DEFAULT_NUISANCE, FitOptions
from etid.fitting.problem import FitProblem, base_parameter_set
from etid.model import exact
from etid.model.options import ModelOptions
from etid.model.registry import BOUNDS_TABLE, BOUNDS_WIDE, MODEL_INDEX, NUISANCE_NAMES, REGISTRY
from etid.model.sensors import SIGNALS, author_nuisance, nuisance_values
from etid.parameter_sets import ParameterSet, parameter_set

__all__ = [
    "BOUNDS_KINDS",
    "DEFAULT_FREE",
    "DEFAULT_NUISANCE",
    "FIT_FULL",
    "FIT_KINDS",
    "FIT_LOCAL",
    "FIT_POLISH",
    "MODE_LABELS",
    "PRESETS",
    "REGISTRY",
    "SIGNALS",
    "Backend",
    "EtidError",
    "FitJobSpec",
    "Run",
    "SliderSpec",
    "default_save_path",
    "load_fit",
    "load_trial",
    "open_backend",
    "parameter_set",
    "read_intervals",
    "run_fit_job",
]

BOUNDS_KINDS = (BOUNDS_TABLE, BOUNDS_WIDE)
MODE_LABELS: dict[int, str] = {int(m): m.name.replace("_", "+") for m in Mode}
"""The combined modes of seed §1.4, as the simulator numbers them."""

DENSE_EVERY = 40
"""The panels' trajectory keeps every 40th step of the exact simulator (10 ms at its 0.25 ms
step, twice the lab's sampling rate): fine enough for a burst (~0.2 s), small enough to
redraw at once (20 ms would cost the browser 10 ms more per redraw)."""

FIT_POLISH = "polish"
FIT_LOCAL = "local"
FIT_FULL = "full"
FIT_KINDS = {
    FIT_POLISH: "polish from the slider values: etid fit's last stage, Nelder–Mead on the exact "
    "simulator over the free parameters and t_start, flow gain and offsets in closed form; it "
    "keeps the behaviour you tuned (bursts) and lowers the weighted cost shown; ~2–5 s",
    FIT_LOCAL: "quick fit from the slider values (etid fit's quick options without screening: "
    "one multiple-shooting start at your values, two smoothing stages, then the polish; the "
    "smooth model may trade bursts for steady growth; ~10 s)",
    FIT_FULL: "full etid fit (as `etid fit`: 512 screened points of which your values are "
    "one, 4 starts, 3 stages, polish and bursting starts; ~30–60 s)",
}
"""What "Fit from here" can run, with the text the page shows."""

_ABSOLUTE_PRESSURES = frozenset(n for n in REGISTRY if REGISTRY[n].offset != 0.0)
"""Parameters that are absolute pressures (seen by the optimiser as gauge)."""


# ---- sliders ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class SliderSpec:
    """One slider: a registry parameter, its range and how to show it.

    ``lo``/``hi`` are the fit's bounds of the kind asked for (Table 1's, or wide), widened to
    take in the start value when it lies outside (``widened`` says so). ``log``: the slider
    moves log10 of the value (the registry's scale). Values are SI (``unit``).
    """

    name: str
    symbol: str
    unit: str
    role: str
    lo: float
    hi: float
    log: bool
    description: str
    start: float
    widened: bool = False
    absolute_pressure: bool = False


def _slider_spec(problem: FitProblem, name: str, start: float) -> SliderSpec:
    p = REGISTRY[name]
    lo, hi = (float(v) for v in problem.bounds(name))
    log = p.scale == "log" and lo > 0
    widened = False
    if not math.isfinite(lo) or not math.isfinite(hi) or hi <= lo:
        raise EtidError(f"parameter {name!r}: no finite range [{lo}, {hi}] for its slider")
    if start < lo or start > hi:
        # a start outside the fit's bounds (a hand-tuned set may be): the slider reaches it
        widened = True
        lo, hi = min(lo, start), max(hi, start)
    return SliderSpec(
        name=name,
        symbol=p.symbol,
        unit=p.unit,
        role=p.role,
        lo=lo,
        hi=hi,
        log=log,
        description=p.description,
        start=float(start),
        widened=widened,
        absolute_pressure=name in _ABSOLUTE_PRESSURES,
    )


# ---- a run of the exact simulator ----------------------------------------------------------
@dataclass(frozen=True)
class Run:
    """The exact simulator for one set of slider values.

    ``t_s`` is data time (model time + ``t_start``) of the dense rows; ``columns`` the
    simulator's columns at those rows (SI, pressures absolute: ``L``, ``L_dot``, ``Lc``,
    ``mode``, ``P_C1``, ``P_C2``, ``P_sensor``, ``f_source``, ``V_C1``, ``V_C2``, ``V_et``,
    ``P_breakaway``, ``P_stuck``); ``rmse`` the per-signal RMSE on the trial's own sample
    times exactly as ``etid fit`` reports it (``pressure_kPa``, ``flow_Lmin`` on the author's
    true-flow scale, ``length_mm``, ``speed_mm_s``); ``cost`` the fit's weighted cost with the
    data's noise levels (its first stage); ``nuisance`` the values used.
    """

    t_s: np.ndarray
    columns: dict[str, np.ndarray]
    rmse: dict[str, float]
    cost: float
    nuisance: dict[str, float]
    finite: bool


_RUN_COLUMNS = {
    "L": exact.C_L,
    "L_dot": exact.C_LDOT,
    "Lc": exact.C_LC,
    "mode": exact.C_MODE,
    "P_C1": exact.C_P1,
    "P_C2": exact.C_P2,
    "P_sensor": exact.C_PSENS,
    "f_source": exact.C_FS,
    "V_C1": exact.C_V1,
    "V_C2": exact.C_V2,
    "V_et": exact.C_VET,
    "P_breakaway": exact.C_PBA,
    "P_stuck": exact.C_PST,
}


# ---- fits from the page -------------------------------------------------------------------
POLISH_MAXFEV = 2000
"""Exact-simulator evaluations of "polish from here" (about 1 ms each)."""
POLISH_ROUNDS = 4
"""The polish runs as this many Nelder–Mead rounds, each from the last one's best point (a
restart also un-sticks a collapsed simplex), with a progress line after each."""


@dataclass(frozen=True)
class FitJobSpec:
    """Everything a fit in another process needs (picklable)."""

    trial: Any
    options: FitOptions
    model_options: ModelOptions
    base: ParameterSet
    start: ParameterSet
    kind: str
    values: dict[str, float]
    """The slider values the fit starts from (free and nuisance, SI)."""
    data_dir: str | None = None
    polish_maxfev: int = POLISH_MAXFEV
    polish_rounds: int = POLISH_ROUNDS

    @property
    def expected_messages(self) -> int:
        """How many progress lines the fit prints (for a progress bar; approximate)."""
        if self.kind == FIT_POLISH:
            return 1 + self.polish_rounds
        o = self.options
        n = 1 + o.n_starts + (1 if o.reweight else 0) + len(o.stages) - 1
        if o.polish:
            n += o.n_polish + (1 if o.n_burst_starts > 0 else 0)
        return n


def _fit_options(kind: str, model: ModelOptions, preset: str, bounds: str, t_end: float, free):
    common = {
        "preset": preset,
        "compartments": model.compartments,
        "split": model.split,
        "bounds": bounds,
        "t_end_s": t_end,
        "free": tuple(free),
    }
    if kind == FIT_LOCAL:
        return FitOptions.quick(n_screen=0, n_starts=1, n_burst_starts=0, **common)
    if kind in (FIT_FULL, FIT_POLISH):
        return FitOptions(**common)
    raise EtidError(f"fit kind {kind!r}: expected one of {', '.join(FIT_KINDS)}")


def run_fit_job(spec: FitJobSpec, progress: Callable[[str], None]) -> dict[str, Any]:
    """Run etid's fit for a :class:`FitJobSpec` (call it in a worker process).

    Returns ``{"values": {name: SI value} (free and nuisance), "rmse": {...} (exact
    simulator, as the read-out), "summary": text, "wall_time_s": s}``.
    """
    problem = FitProblem(spec.trial, spec.options, spec.model_options, spec.base, start=spec.start)
    if spec.kind == FIT_POLISH:
        return _polish_job(problem, spec, progress)
    from etid.fitting.fit import fit

    result = fit(problem, progress, spec.data_dir)
    values = {n: float(result.parameters[n]) for n in result.free}
    values.update({n: float(result.nuisance[n]) for n in problem.nuisance})
    return {
        "values": values,
        "rmse": result.rmse["exact"].as_dict(),
        "summary": result.summary(),
        "wall_time_s": float(result.wall_time_s),
    }


def _polish_job(
    problem: FitProblem, spec: FitJobSpec, progress: Callable[[str], None]
) -> dict[str, Any]:
    """etid fit's polish (:func:`etid.fitting.polish.polish`) from the slider values, in
    rounds."""
    import time

    from etid.fitting.polish import polish

    t0 = time.perf_counter()
    values = {k: float(v) for k, v in spec.values.items()}
    cost = problem.evaluate(values, profile=False)[0]
    progress(f"start: weighted cost {cost:.4g} (exact simulator)")
    per_round = max(20, spec.polish_maxfev // spec.polish_rounds)
    for k in range(spec.polish_rounds):
        r = polish(problem, values, per_round)
        if r.cost <= cost:
            values, cost = {**values, **r.values}, float(r.cost)
        progress(
            f"polish {k + 1}/{spec.polish_rounds} (Nelder–Mead, exact simulator): weighted cost "
            f"{cost:.4g} after {r.nfev} evaluations ({r.wall_time_s:.1f} s)"
        )
    keep = set(problem.free) | set(problem.nuisance)
    values = {k: float(v) for k, v in values.items() if k in keep}
    rmse = problem.exact_scores(values).as_dict()
    return {
        "values": values,
        "rmse": rmse,
        "summary": f"polish from the slider values: weighted cost {cost:.4g}",
        "wall_time_s": time.perf_counter() - t0,
    }


# ---- the backend --------------------------------------------------------------------------
@dataclass
class Backend:
    """One trial, one start, the sliders and the exact simulator on the fit's window."""

    trial: Any
    base: ParameterSet
    model_options: ModelOptions
    preset: str
    bounds_kind: str
    t_end_s: float
    start_values: dict[str, float]
    start_label: str
    specs: dict[str, SliderSpec]
    problem: FitProblem
    intervals: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    intervals_source: str | None = None
    data_dir: str | None = None
    _dense: dict[float, np.ndarray] = field(default_factory=dict, repr=False)

    # ---- what the page shows about the trial ----------------------------------------------
    @property
    def trial_id(self) -> str:
        return str(self.trial.id)

    @property
    def campaign(self) -> str:
        return str(self.trial.info.campaign)

    @property
    def free(self) -> tuple[str, ...]:
        return tuple(n for n in self.specs if self.specs[n].role == ROLE_FREE)

    @property
    def nuisance(self) -> tuple[str, ...]:
        return tuple(n for n in self.specs if self.specs[n].role == ROLE_NUISANCE)

    @property
    def P_atm(self) -> float:
        """The model's atmospheric pressure [Pa]."""
        return float(self.base["Patm"])

    @property
    def two_compartments(self) -> bool:
        return self.model_options.compartments == 2

    @property
    def compartment_names(self) -> dict[str, str]:
        if self.model_options.split == SPLIT_SUPPLY_LINE:
            return {"C1": "supply line", "C2": "housing + tube"}
        if self.model_options.split == SPLIT_HOUSING:
            return {"C1": "housing", "C2": "everted tube"}
        return {"C1": "compartment 1", "C2": "compartment 2"}

    @property
    def sensed_compartment(self) -> str:
        """Which compartment's pressure the sensor reads (``P_C1`` or ``P_C2``)."""
        if not self.two_compartments:
            return "P_C1"
        return "P_C2" if self.model_options.split == SPLIT_SUPPLY_LINE else "P_C1"

    @property
    def author_flow_gain(self) -> float:
        """The flow scale the RMSE of flow is reported on (the author's ×10 for May)."""
        return float(self.problem.author_flow_gain)

    def describe(self) -> str:
        mo = self.model_options
        return (
            f"{self.trial_id} ({self.campaign}), start: {self.start_label}; model: "
            f"{mo.compartments}-compartment, split {mo.split}, preset {self.preset}; "
            f"bounds: {'Table 1' if self.bounds_kind == BOUNDS_TABLE else 'wide'}; "
            f"window 0–{self.problem.t[-1]:.2f} s"
        )

    def data(self, nuisance: Mapping[str, float]) -> dict[str, np.ndarray]:
        """The trial's samples on the window in model units (as the seed's figures and
        ``etid plot`` show them): data time ``t_s``, sensed pressure ``P_gauge`` [Pa gauge]
        (− P_offset), source flow ``f_source`` [m³/s] (÷ flow gain), everted length ``L``
        [m] (− L_offset) and the reel's speed ``L_dot`` [m/s]."""
        nu = nuisance_values(nuisance)
        d = self._window_data
        return {
            "t_s": d[T],
            "P_gauge": d[P_GAUGE] - nu["P_offset"],
            "f_source": d[FLOW] / nu["flow_gain"],
            "L": d[L_REEL] - nu["L_offset"],
            "L_dot": d[L_DOT_REEL],
        }

    @functools.cached_property
    def _window_data(self) -> dict[str, np.ndarray]:
        d = self.trial.window(self.t_end_s).data
        return {c: d[c].to_numpy(float) for c in (T, P_GAUGE, FLOW, L_REEL, L_DOT_REEL)}

    # ---- the exact simulator --------------------------------------------------------------
    def _dense_steps(self, n_steps: int) -> np.ndarray:
        steps = self._dense.get(n_steps)
        if steps is None:
            steps = np.arange(0, n_steps, DENSE_EVERY, dtype=np.int64)
            self._dense[n_steps] = steps
        return steps

    def simulate(self, values: Mapping[str, float]) -> Run:
        """The exact simulator for slider values (missing ones: the start's).

        One run records both the dense rows of the panels and the rows at the trial's sample
        times, which are scored exactly as :meth:`etid.problem.FitProblem.exact_scores` does.
        """
        vals = {**self.start_values, **values}
        pr = self.problem
        p = pr.model_vector(vals)
        nu = nuisance_values({k: vals[k] for k in NUISANCE_NAMES if k in vals})
        t0 = nu["t_start"]
        n = pr.n_steps(t0)
        samples = pr.sample_steps(t0)
        dense = self._dense_steps(n)
        rec = np.concatenate([samples, dense])
        order = np.argsort(rec, kind="stable")
        rows_sorted = exact.run(
            p, self.model_options, pr.options.dt_exact_s, n, rec[order], specialised=True
        )
        rows = np.empty_like(rows_sorted)
        rows[order] = rows_sorted
        at_samples, dense_rows = rows[: len(samples)], rows[len(samples) :]
        P_atm = float(p[MODEL_INDEX["Patm"]])
        pred = pr.predictions(at_samples, P_atm, nu)
        finite = bool(np.all(np.isfinite(rows)))
        rmse = pr.scores(pred).as_dict() if finite else dict.fromkeys(_RMSE_KEYS, math.inf)
        cost = pr.weighted_cost(pred) if finite else math.inf
        return Run(
            t_s=dense_rows[:, exact.C_T] + t0,
            columns={k: dense_rows[:, c] for k, c in _RUN_COLUMNS.items()},
            rmse=rmse,
            cost=float(cost),
            nuisance=nu,
            finite=finite,
        )

    def best_offsets(self, values: Mapping[str, float]) -> dict[str, float]:
        """The flow gain and the pressure and length offsets that fit the data best for these
        values, in closed form and within their bounds (as ``etid fit``'s screen does)."""
        vals = {**self.start_values, **values}
        pr = self.problem
        p = pr.model_vector(vals)
        t0 = float(vals.get("t_start", 0.0))
        rows = pr.exact_rows(p, t0)
        nu = pr.profile_nuisance(rows, float(p[MODEL_INDEX["Patm"]]), t0, vals)
        return {k: float(nu[k]) for k in ("flow_gain", "P_offset", "L_offset") if k in self.specs}

    # ---- fits, files ------------------------------------------------------------------------
    def fit_job(self, values: Mapping[str, float], kind: str = FIT_POLISH) -> FitJobSpec:
        """What "Fit from here" runs: etid's fit (``kind`` in :data:`FIT_KINDS`) from the
        values, with this backend's known values, model options, bounds and window."""
        vals = {**self.start_values, **values}
        start = self.parameter_set(vals, name=f"tuned {self.trial_id}")
        options = _fit_options(
            kind, self.model_options, self.preset, self.bounds_kind, self.t_end_s, self.free
        )
        return FitJobSpec(
            trial=self.trial,
            options=options,
            model_options=self.model_options,
            base=start,
            start=start,
            kind=kind,
            values={k: float(vals[k]) for k in self.specs},
            data_dir=self.data_dir,
        )

    def parameter_set(self, values: Mapping[str, float], name: str) -> ParameterSet:
        """The start's set with the slider values (free and nuisance) applied."""
        vals = {k: float(v) for k, v in values.items() if k in REGISTRY}
        mo = self.model_options
        return ParameterSet(
            {**self.base.values, **vals},
            name=name,
            source=(
                f"etid tune of {self.trial_id} from {self.start_label} "
                f"({datetime.now(UTC).isoformat(timespec='seconds')})"
            ),
            structure={
                "compartments": mo.compartments,
                "split": mo.split,
                "radius_profile": mo.radius_profile,
            },
        )

    def write_parameter_file(
        self, path: str | Path, values: Mapping[str, float], name: str | None = None
    ) -> Path:
        """Write the values as an etid parameter set (``.toml`` or ``.json``, atomically),
        loadable with ``--params FILE``; the nuisance values are kept in it."""
        path = Path(path).expanduser()
        if path.suffix not in (".toml", ".json"):
            raise EtidError(f"{path}: expected a .toml or .json file name")
        vals = {**self.start_values, **values}
        return self.parameter_set(vals, name or f"tuned {self.trial_id}").write(path)


_RMSE_KEYS = ("pressure_kPa", "flow_Lmin", "length_mm", "speed_mm_s")


# ---- opening a backend --------------------------------------------------------------------
def load_trial(trial_id: str, data_dir: str | None = None) -> Any:
    """A trial of the manifest (or ``demo``), as ``--trial`` loads it."""
    from etid.trials import load_trial as _load

    return _load(trial_id, data_dir)


def load_fit(path: str | Path) -> Any:
    """A saved fit (``fits/<trial>.json``), as ``--fit`` loads it."""
    from etid.fitting.result import FitResult

    return FitResult.load(path)


def _load_trial(trial_id: str | None, data: str | None, rig: str | None, data_dir: str | None):
    from etid.trials import read_recording

    if data:
        return read_recording(data, rig=rig)
    if trial_id:
        return load_trial(trial_id, data_dir)
    return None


def _author_or_set_nuisance(trial: Any, ps: ParameterSet) -> dict[str, float]:
    """Nuisance values stored in the set win; the rest follow the author's conventions for
    the trial's campaign (what ``etid simulate --trial`` uses for his sets)."""
    if trial.id == DEMO_TRIAL:
        base = nuisance_values(ps.values)
    else:
        base = author_nuisance(str(trial.info.campaign), ps["Patm"])
    base.update({k: float(ps.values[k]) for k in NUISANCE_NAMES if k in ps.values})
    return base


def _default_start(trial: Any, preset: str, compartments: int | None, data_dir: str | None):
    """The trial's hand-tuned set (``etid simulate --trial``), the demo set, else the rig's
    known values with the registry's defaults."""
    if trial.id == DEMO_TRIAL:
        return parameter_set("demo"), "the demo set"
    ref = trial.info.reference_set
    if ref is not None:
        group = "1comp" if compartments == 1 else "2comp"
        try:
            ps = parameter_set(f"{group}/set{ref}", data_dir)
            return ps, f"the author's hand-tuned set {group}/set{ref}"
        except EtidError:
            pass
    mo = ModelOptions().replace(compartments=compartments or 2)
    ps = base_parameter_set(trial, mo)
    return ps, "the rig's known values and the registry's defaults"


def default_save_path(trial_id: str) -> Path:
    """Where "Save" writes by default: ``etid_tune_<trial>.toml`` in the working folder."""
    return Path.cwd() / f"etid_tune_{trial_id}.toml"


def read_intervals(path: str | Path | None) -> dict[str, tuple[float, float, float]]:
    """95 % intervals of an identification result: ``{name: (value, lo, hi)}``.

    The file (``fits/<trial>.identify.json``) holds ``{"parameters": [{"name", "value",
    "ci95": [lo, hi]}, ...]}`` in SI units. Read defensively: an absent or unreadable file, an
    entry without a known name, a finite value or two numbers gives nothing for it; an open
    side (``null``) is returned as ±inf.
    """
    if path is None:
        return {}
    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except (OSError, ValueError):
        return {}
    entries = d.get("parameters") if isinstance(d, dict) else None
    if not isinstance(entries, list):
        return {}
    out: dict[str, tuple[float, float, float]] = {}
    for e in entries:
        if not isinstance(e, dict) or e.get("name") not in REGISTRY:
            continue
        ci = e.get("ci95")
        if not isinstance(ci, list | tuple) or len(ci) != 2:
            continue
        try:
            value = float(e.get("value"))
            lo = -math.inf if ci[0] is None else float(ci[0])
            hi = math.inf if ci[1] is None else float(ci[1])
        except (TypeError, ValueError):
            continue
        if math.isfinite(value) and not math.isnan(lo) and not math.isnan(hi) and lo <= hi:
            out[str(e["name"])] = (value, lo, hi)
    return out


def _intervals_path(trial_id: str, explicit: str | None, fit_file: str | None) -> Path | None:
    from etid.paths import fits_dir

    if explicit:
        return Path(explicit)
    name = f"{trial_id}.identify.json"
    candidates = []
    if fit_file:
        candidates.append(Path(fit_file).with_name(name))
    try:
        candidates.append(fits_dir() / name)
    except EtidError:
        pass
    for c in candidates:
        if c.is_file():
            return c
    return None


def open_backend(
    *,
    trial: str | None = None,
    data: str | None = None,
    rig: str | None = None,
    params: str | None = None,
    fit: str | None = None,
    bounds: str = BOUNDS_TABLE,
    t_end: float | None = None,
    preset: str | None = None,
    model: str | None = None,
    identify: str | None = None,
    data_dir: str | None = None,
) -> Backend:
    """A :class:`Backend` from the ``etid tune`` options (see ``etid tune --help``).

    The start is ``fit`` (a saved fit: its values, nuisance, model options and window), else
    ``params`` (a set by name or file; nuisance values in the file are used, the rest follow
    the author's conventions), else the trial's hand-tuned set. Raises :class:`EtidError`
    on bad input.

    >>> backend = open_backend(trial="demo")
    >>> sorted(backend.nuisance)
    ['L_offset', 'P_offset', 'flow_gain', 't_start']
    """
    if bounds not in BOUNDS_KINDS:
        raise EtidError(f"--bounds {bounds!r}: expected table or wide")
    if model not in (None, "one", "two"):
        raise EtidError(f"--model {model!r}: expected one or two")
    if preset is not None and preset not in PRESETS:
        raise EtidError(f"--preset {preset!r}: expected one of {', '.join(PRESETS)}")
    compartments = None if model is None else (1 if model == "one" else 2)
    tr = _load_trial(trial, data, rig, data_dir)
    free: tuple[str, ...] | None = None
    if fit:
        res = load_fit(fit)
        if tr is None:
            tr = _load_trial(res.trial_id, None, None, data_dir)
        elif tr.id != res.trial_id:
            raise EtidError(f"{fit}: a fit of trial {res.trial_id}, not of {tr.id}")
        ps = res.parameter_set()
        mo = res.options()
        preset = preset or res.preset
        nu = nuisance_values(res.nuisance)
        free = tuple(res.free)
        t_end = t_end if t_end is not None else float(res.fit_options.get("t_end_s", 8.0))
        label = f"the fit {Path(fit).name}"
    else:
        if tr is None:
            raise EtidError("tune needs --trial ID, --data FILE (with --rig) or --fit FILE")
        preset = preset or PRESET_EVTMOD
        if params:
            ps, label = parameter_set(params, data_dir), f"the set {params}"
        else:
            ps, label = _default_start(tr, preset, compartments, data_dir)
        mo = ps.options(preset)
        nu = _author_or_set_nuisance(tr, ps)
    if compartments is not None:
        mo = mo.replace(compartments=compartments)
    t_end = 8.0 if t_end is None else float(t_end)
    if not (math.isfinite(t_end) and t_end > 0):
        raise EtidError(f"--t-end {t_end!r}: expected a positive time in s")
    opts = FitOptions(
        preset=preset,
        compartments=mo.compartments,
        split=mo.split,
        bounds=bounds,
        t_end_s=t_end,
        **({"free": free} if free is not None else {}),
    )
    problem = FitProblem(tr, opts, mo, ps, start=ps)
    start = {n: float(ps[n]) for n in opts.free}
    start.update({n: float(nu[n]) for n in opts.nuisance})
    specs = {n: _slider_spec(problem, n, start[n]) for n in (*opts.free, *opts.nuisance)}
    ipath = _intervals_path(tr.id, identify, fit)
    return Backend(
        trial=tr,
        base=ps,
        model_options=mo,
        preset=preset,
        bounds_kind=bounds,
        t_end_s=t_end,
        start_values=start,
        start_label=label,
        specs=specs,
        problem=problem,
        intervals=read_intervals(ipath),
        intervals_source=str(ipath) if ipath is not None else None,
        data_dir=data_dir,
    )


FLOW_LPM_PER_M3_S = 1.0 / M3_S_PER_LPM
"""L/min per m³/s (for the panels)."""
