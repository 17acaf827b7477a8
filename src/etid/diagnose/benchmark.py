"""Checked on data whose effect is withheld: ``etid diagnose --benchmark``.

Each case is a synthetic trial (:mod:`etid.synthetic`: the exact simulator at a finer step,
the lab's CSV format, lab-like correlated and quantised sensor noise) of a random baseline
truth — one compartment, effects off, thresholds and source drawn around a start-stop demo —
with at most one effect switched on at a random plausible magnitude (the effect's ``plausible``
range). The case is written to disk, read back through the path a user's file takes
(:func:`etid.data.read_recording` with its rig file) and diagnosed without being told the
effect. Kinds of case:

- ``library``: one effect of the library (those with ``benchmark=True``);
- ``control``: no effect (nothing may be named: the verdict must be ``none``, or at worst
  ``unexplained``);
- ``outside``: an effect the library lacks — a sinusoidal supply-pressure disturbance, a
  pressure-sensor non-linearity, a length error once per reel turn — which must come out
  ``unexplained`` with ``located`` on the right signal.

The summary: the confusion matrix (true vs named), top-1 accuracy in the library, false
alarms of the controls, the outside effects' ``unexplained`` rate and location, the error of
the fitted magnitudes and the shrink of the RMSE.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pandas as pd
import tomli_w

from etid._io import atomic_write_text
from etid.data import read_recording
from etid.diagnose.effects import LIBRARY, Effect
from etid.diagnose.result import DiagnoseResult
from etid.diagnose.run import Settings, diagnose
from etid.diagnose.selection import EXPLAINS, explaining_signals
from etid.diagnose.spec import baseline_options
from etid.diagnose.structure import excess_of
from etid.model.options import ModelOptions
from etid.model.registry import REGISTRY
from etid.parameter_sets import parameter_set
from etid.synthetic import (
    SyntheticSpec,
    lab_derivative,
    lab_second_derivative,
    rig_values,
    write_trial,
)

DURATION_S = 6.0
OUTSIDE = ("supply_sine", "pressure_nonlinearity", "encoder_once_per_turn")
OUTSIDE_SIGNAL = {
    "supply_sine": ("pressure", "flow"),
    "pressure_nonlinearity": ("pressure",),
    "encoder_once_per_turn": ("length",),
}
"""Where each outside effect lives (``located`` must name one of these signals)."""


@dataclass(frozen=True)
class Case:
    """One benchmark trial: ``kind`` (library, control, outside), the true ``effect`` id
    (``none`` for controls), its true parameter values, and the seed."""

    name: str
    kind: str
    effect: str
    truth: dict[str, float]
    seed: int


def baseline_truth(rng: np.random.Generator) -> dict[str, float]:
    """A random start-stop truth of the baseline model (effects off)."""
    pba = 112_000.0 + rng.uniform(-1500.0, 1500.0)
    return {
        "Psource": 121_000.0 + rng.uniform(-2000.0, 3000.0),
        "Rsource": 1.2e8 * math.exp(rng.uniform(-0.2, 0.2)),
        "Kdrag": 0.8 * math.exp(rng.uniform(-0.3, 0.3)),
        "K2drag": 0.0,
        "threshold_taper": 0.0,
        "PBA_static": pba,
        "PHalt_dyn": pba - rng.uniform(2000.0, 4000.0),
        "Tau_coulomb": 2.0e-3 * math.exp(rng.uniform(-0.3, 0.3)),
        "Lmax": rng.uniform(0.5, 0.6),
    }


def _draw(f, rng: np.random.Generator, ref: float) -> float:
    lo, hi = f.plausible
    if f.plausible_alt is not None and rng.random() < 0.5:
        lo, hi = f.plausible_alt
    v = math.exp(rng.uniform(math.log(lo), math.log(hi))) if f.log else rng.uniform(lo, hi)
    return v * ref if f.relative else v


def effect_truth(e: Effect, rng: np.random.Generator, base: dict[str, float]) -> dict[str, float]:
    ps = parameter_set("demo")
    out = {}
    for f in e.frees:
        ref = float(base.get(f.name, ps[f.name])) if f.relative else 1.0
        out[f.name] = _draw(f, rng, ref)
    return out


def cases(seed: int = 0, per_effect: int = 1, controls: int = 4, outside: int = 1) -> list[Case]:
    """The benchmark's cases: every benchmarked library effect ``per_effect`` times, the
    controls and each outside effect ``outside`` times, with seeds from ``seed``."""
    rng = np.random.default_rng(seed)
    out: list[Case] = []
    k = 0
    for e in LIBRARY.values():
        if not e.benchmark:
            continue
        for j in range(per_effect):
            k += 1
            out.append(Case(f"{e.id}_{j}", "library", e.id, {}, seed * 1000 + k))
    for j in range(controls):
        k += 1
        out.append(Case(f"control_{j}", "control", "none", {}, seed * 1000 + k))
    for name in OUTSIDE:
        for j in range(outside):
            k += 1
            out.append(Case(f"{name}_{j}", "outside", name, {}, seed * 1000 + k))
    rng.shuffle(out)
    return out


def _outside_truth(name: str, rng: np.random.Generator) -> dict[str, float]:
    if name == "supply_sine":
        return {
            "supply_sine_Pa": rng.uniform(1000.0, 2000.0),
            "supply_sine_hz": rng.uniform(1.5, 3.0),
        }
    if name == "pressure_nonlinearity":
        return {"beta_per_10kPa": rng.uniform(0.10, 0.2)}
    return {"amplitude_mm": rng.uniform(4.0, 8.0), "phase_rad": rng.uniform(0, 2 * math.pi)}


def write_case(case: Case, folder: Path) -> tuple[Path, Path, dict[str, Any]]:
    """Write the case's CSV and rig file; returns (csv, rig, truth record)."""
    rng = np.random.default_rng(case.seed)
    base = baseline_truth(rng)
    options: ModelOptions = baseline_options()
    values = dict(base)
    truth: dict[str, float] = {}
    nuisance = {
        "t_start": rng.uniform(-0.3, -0.05),
        "L_offset": rng.uniform(-0.05, -0.01),
        "flow_gain": 1.0,
        "P_offset": 0.0,
    }
    post: dict[str, float] = {}
    if case.kind == "library":
        e = LIBRARY[case.effect]
        ref = {**{n: float(parameter_set("demo")[n]) for n in ("J",)}, **base}
        truth = effect_truth(e, rng, ref)
        if e.options:
            options = options.replace(**dict(e.options))
        for k, v in truth.items():
            # sensor parameters (gain, offset, lags, delays) are nuisance values, not model
            # parameters: in the parameter set the exact simulator would ignore them
            if k in nuisance or not REGISTRY[k].in_model:
                nuisance[k] = v
            else:
                values[k] = v
    elif case.kind == "outside":
        truth = _outside_truth(case.effect, rng)
        if case.effect == "supply_sine":
            options = options.replace(supply_dynamics=True)
            values.update(truth, supply_ramp_s=1e-4)
        else:
            post = truth
    params = parameter_set("demo").with_values(**values)
    spec = SyntheticSpec(params, options, DURATION_S, case.seed, nuisance)
    files = write_trial(spec, folder / case.name)
    # the rig file tells what a lab knows: the baseline truth's known values, not the effect's
    rig = {
        "name": f"synthetic {case.name}",
        "description": "known values of the rig (the withheld effect is not among them)",
        "known": rig_values(parameter_set("demo").with_values(**base)),
    }
    atomic_write_text(files.rig, tomli_w.dumps(rig))
    if post:
        _post_process(files.csv, case.effect, post)
    record = {
        "case": case.name,
        "kind": case.kind,
        "effect": case.effect,
        "truth": truth,
        "baseline_truth": base,
        "nuisance": nuisance,
    }
    return files.csv, files.rig, record


def _post_process(csv: Path, name: str, p: dict[str, float]) -> None:
    """Apply an outside sensor effect to a written CSV (and its derivative columns)."""
    df = pd.read_csv(csv)
    t = df["time_sec"].to_numpy()
    if name == "pressure_nonlinearity":
        P = df["press_psi_1"].to_numpy()
        ref = 10_000.0 / 6894.757
        stem, y = "press_psi", P * (1.0 + p["beta_per_10kPa"] * P / ref)
    else:
        L = df["reel_lin_mm_1"].to_numpy()
        th = df["reel_radians_1"].to_numpy()
        stem = "reel_lin_mm"
        y = L + p["amplitude_mm"] * (np.sin(th + p["phase_rad"]) - np.sin(p["phase_rad"]))
    y2 = lab_derivative(y, t)
    df[f"{stem}_1"], df[f"{stem}_2"], df[f"{stem}_3"] = y, y2, lab_second_derivative(y2, t)
    atomic_write_text(csv, df.to_csv(index=False, float_format="%.15g"))


def run_case(case: Case, folder: Path, settings: Settings) -> tuple[dict[str, Any], DiagnoseResult]:
    """Write, read back as a user's file, diagnose; the record of the outcome."""
    csv, rig, record = write_case(case, folder)
    trial = read_recording(csv, rig=rig)
    res = diagnose(trial, settings)
    record.update(outcome(record, res))
    res.benchmark = record
    res.save(folder / f"{case.name}.diagnose.json")
    return record, res


def outcome(record: dict[str, Any], res: DiagnoseResult) -> dict[str, Any]:
    """What the diagnosis named, whether that is right, the magnitude error and shrink."""
    kind, eff = record["kind"], record["effect"]
    named = res.verdict
    if kind == "library":
        aliases = (eff, *LIBRARY[eff].aliases)
        correct = named in aliases
    elif kind == "control":
        correct = named == "none"
    else:
        located = res.located or {}
        correct = named == "unexplained" and located.get("signal") in OUTSIDE_SIGNAL[eff]
    mag_err = {}
    if kind == "library" and res.selected and res.selected[0]["effect"] == eff:
        for k, v in record["truth"].items():
            got = res.selected[0]["parameters"].get(k)
            if got is not None and v != 0:
                mag_err[k] = (got - v) / abs(v)
    return {
        "named": named,
        "correct": bool(correct),
        "magnitude_error": mag_err,
        "shrink": res.selected[0]["shrink"] if res.selected else {},
        "located": res.located,
        "wall_time_s": res.wall_time_s,
    }


def rescored_verdict(res: DiagnoseResult) -> str:
    """The verdict of a saved diagnosis under the current rule
    (:data:`etid.diagnose.selection.EXPLAINS` of the most structured signal's squared
    residual), from what it saved — the first selected effect's shrink and the baseline's
    structure — without refitting."""
    if not res.selected:
        return res.verdict
    st = {
        s: SimpleNamespace(
            structured=d["structured"], excess=excess_of(d["ratio"], d["noise_ratio"])
        )
        for s, d in res.structure["baseline"].items()
    }
    shrink = res.selected[0]["shrink"]
    share = max(1.0 - shrink[s] ** 2 for s in explaining_signals(st))
    return res.selected[0]["effect"] if share >= EXPLAINS else "unexplained"


def summarise(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Confusion matrix, accuracies, false alarms, magnitude errors and shrink."""
    df = pd.DataFrame(records)
    lib = df[df["kind"] == "library"]
    ctl = df[df["kind"] == "control"]
    out_ = df[df["kind"] == "outside"]
    confusion = pd.crosstab(df["effect"], df["named"]).to_dict()
    mag = [abs(v) for d in lib["magnitude_error"] for v in d.values()] if len(lib) else []
    shrink = [min(d.values()) for d in lib["shrink"] if d] if len(lib) else []
    return {
        "n_cases": len(df),
        "top1_library": float(lib["correct"].mean()) if len(lib) else float("nan"),
        "false_alarms": float((ctl["named"] != "none").mean()) if len(ctl) else float("nan"),
        "control_named_effect": float((~ctl["named"].isin(["none", "unexplained"])).mean())
        if len(ctl)
        else float("nan"),
        "outside_unexplained": float((out_["named"] == "unexplained").mean())
        if len(out_)
        else float("nan"),
        "outside_located_right": float(out_["correct"].mean()) if len(out_) else float("nan"),
        "median_abs_magnitude_error": float(np.median(mag)) if mag else float("nan"),
        "median_best_shrink": float(np.median(shrink)) if shrink else float("nan"),
        "median_wall_time_s": float(df["wall_time_s"].median()),
        "confusion": confusion,
    }


def run_benchmark(
    folder: Path,
    seed: int = 0,
    settings: Settings | None = None,
    per_effect: int = 1,
    controls: int = 4,
    outside: int = 1,
    progress: Callable[[str], None] | None = None,
    only: Sequence[str] | None = None,
    rescore: bool = False,
) -> dict[str, Any]:
    """Every case (resumable: a case whose result file exists is read back); ``only``: just
    the cases of these names (their seeds as in the full benchmark); ``rescore``: saved
    cases get the current rule's verdict (:func:`rescored_verdict`)."""
    settings = settings or Settings(t_end_s=DURATION_S, transfer=False)
    folder.mkdir(parents=True, exist_ok=True)
    records = []
    for c in cases(seed, per_effect, controls, outside):
        if only is not None and c.name not in only:
            continue
        path = folder / f"{c.name}.diagnose.json"
        if path.is_file():
            try:
                saved = DiagnoseResult.load(path)
            except Exception:
                saved = None
            if saved is not None:
                if rescore:
                    saved.verdict = rescored_verdict(saved)
                    saved.benchmark.update(outcome(saved.benchmark, saved))
                records.append(saved.benchmark)
                continue
        rec, _ = run_case(c, folder, settings)
        records.append(rec)
        if progress:
            progress(
                f"{c.name}: named {rec['named']} ({'right' if rec['correct'] else 'WRONG'}, "
                f"{rec['wall_time_s']:.0f} s)"
            )
    summary = summarise(records)
    atomic_write_text(
        folder / "summary.json",
        json.dumps({"summary": summary, "cases": records}, indent=1, default=float),
    )
    return {"summary": summary, "cases": records}
