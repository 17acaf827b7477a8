"""Text about results for the people who read them: the one-line verdict of a fit."""

from __future__ import annotations

from typing import Any

from etid.fitting.result import FitResult

_CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def _fitter_verdict(res: FitResult) -> str | None:
    """The fitter's own verdict on the optimum, when the result carries one."""
    for holder in (res, getattr(res, "solver", None)):
        v: Any = getattr(holder, "verdict", None)
        if isinstance(v, str) and v:
            return v
        optimum: Any = getattr(holder, "optimum", None)
        if isinstance(optimum, dict):
            optimum = optimum.get("verdict")
        else:
            optimum = getattr(optimum, "verdict", None)
        if isinstance(optimum, str) and optimum:
            return optimum
    return None


def fit_verdict(res: FitResult) -> str:
    """One line a user understands: how the solver ended, the exact simulator's errors, the
    comparison with the author's hand-tuned set and the parameters that ended on a bound.

    The fitter's own verdict on the optimum leads when the result has one."""
    e = res.rmse["exact"]
    parts = []
    own = _fitter_verdict(res)
    if own:
        parts.append(own)
    if not e.is_finite():
        return "verdict: unreliable: the exact simulator's errors are not finite " + (
            f"(P {e.pressure_kPa}, flow {e.flow_Lmin}, L {e.length_mm}): do not use this fit"
        )
    if not own:
        status = res.solver.status
        if status in _CONVERGED:
            parts.append("converged")
        elif status == "Maximum_Iterations_Exceeded":
            parts.append(
                "reached its iteration budget (IPOPT), then validated on the exact simulator"
            )
        else:
            parts.append(f"the solver stopped with {status}; validated on the exact simulator")
    parts.append(
        f"exact RMSE P {e.pressure_kPa:.4g} kPa, flow {e.flow_Lmin:.4g} L/min, "
        f"L {e.length_mm:.4g} mm"
    )
    hand = res.rmse.get("hand_tuned")
    if hand is not None and hand.is_finite():
        worse = [
            name
            for name, a, b in (
                ("pressure", e.pressure_kPa, hand.pressure_kPa),
                ("flow", e.flow_Lmin, hand.flow_Lmin),
                ("length", e.length_mm, hand.length_mm),
            )
            if not a < b
        ]
        parts.append(
            "better than the author's hand-tuned set on every signal"
            if not worse
            else "not better than the author's hand-tuned set on " + ", ".join(worse)
        )
    if res.at_bounds:
        names = ", ".join(f"{k} ({v})" for k, v in res.at_bounds.items())
        n = len(res.at_bounds)
        widen = res.fit_options.get("bounds") == "table" and any(
            k in res.free for k in res.at_bounds
        )
        parts.append(
            f"{n} parameter{'s' if n > 1 else ''} at a bound: {names}"
            + ("; --bounds wide frees them" if widen else "")
        )
    return "verdict: " + "; ".join(parts)
