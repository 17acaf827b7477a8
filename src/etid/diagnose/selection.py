"""Which effect: score each candidate's refit against the current model, rank, select forward.

Each candidate is scored against the model it extends (the baseline, then the baseline with
the effects selected so far) by:

- **the likelihood ratio** with the residual correlation accounted for: Λ = Σ_s N_eff,s ·
  ln(σ̂²_s,before / σ̂²_s,after) over the fitted samples, N_eff the effective sample size of the
  candidate's residual (:mod:`etid.diagnose.likelihood`); its p-value against χ²(k) for the k
  extra parameters (at least 1: an option switch is charged one), and the information
  criterion ΔBIC = Λ − k·ln(Σ N_eff) (> 0: supported);
- **the held-out segment**: the same Λ on the samples the fit did not see (> 0: better);
- **the held-out trial** of the same tube, for real trials (nuisances and Psource refitted);
- **the signature**: the cosine between the current residual and the effect's predicted
  signature — the change its parameters make at the current optimum, with the part the current
  parameters can absorb projected out (a score test's direction).

A candidate is significant when its p-value is below ``ALPHA`` divided by the number of
candidates (Bonferroni), ΔBIC > 0 and the held-out segment does not get worse. The best
significant candidate (by ΔBIC) is selected and the search repeats from it, until nothing
significant is left. An effect *explains* the gap when it removes at least ``EXPLAINS`` of the
squared residual of the most structured signal (the one furthest from noise, where the gap is
located: a 2 % flow gain that cleans up a flow residual three times the noise does not explain
a pressure residual thirty times it).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import stats

from etid.diagnose.effects import LIBRARY, Effect
from etid.diagnose.evaluate import SIGNALS, Evaluator
from etid.diagnose.likelihood import effective_sizes, mean_squares
from etid.diagnose.refit import Fit, jacobian
from etid.diagnose.residuals import most_structured
from etid.diagnose.spec import ModelSpec

ALPHA = 0.01
"""Family-wise false-alarm rate of one selection round (divided over the candidates)."""
EXPLAINS = 0.5
"""Share of the most structured signal's squared residual an effect must remove to explain
the gap."""
TIE_BIC = 2.0
"""ΔBIC differences below this are broken by the signature match."""


@dataclass
class Score:
    """One candidate's evidence against the model it extends (see the module docstring)."""

    effect: str
    df: int
    lr: float
    p_value: float
    delta_bic: float
    held_out: float
    signature: float
    explains: float
    n_eff: float
    values: dict[str, float] = field(default_factory=dict)
    held_out_trial: float | None = None
    significant: bool = False
    m2ll: float = float("nan")

    def to_dict(self) -> dict:
        d = {
            "effect": self.effect,
            "score": float(self.delta_bic),
            "lr": float(self.lr),
            "df": int(self.df),
            "p_value": float(self.p_value),
            "held_out": float(self.held_out),
            "held_out_trial": None if self.held_out_trial is None else float(self.held_out_trial),
            "signature": float(self.signature),
            "explains": float(self.explains),
            "n_eff": float(self.n_eff),
            "significant": bool(self.significant),
            "parameters": {k: float(v) for k, v in self.values.items()},
        }
        return d


def applicable(e: Effect, spec: ModelSpec, known: Mapping[str, float]) -> bool:
    """Whether a candidate can extend ``spec``: not applied yet, not all its parameters
    declared known, and no option it switches already switched differently."""
    if e.id in spec.effects:
        return False
    if e.frees and all(f.name in known for f in e.frees):
        return False
    applied = {k: v for eid in spec.effects for k, v in LIBRARY[eid].options}
    return all(applied.get(k, v) == v for k, v in e.options)


def _log_ms(ms: Mapping[str, float], floor: Mapping[str, float]) -> dict[str, float]:
    return {s: float(np.log(max(ms[s], floor[s] ** 2))) for s in ms}


def likelihood_ratio(
    before: Fit, after: Fit, mask: np.ndarray, floor: Mapping[str, float]
) -> tuple[float, float]:
    """(Λ, Σ N_eff) of ``after`` against ``before`` on the samples of ``mask``."""
    if not mask.any():
        return 0.0, 0.0
    r0, r1 = before.residuals, after.residuals
    n_eff = effective_sizes(r1, mask)
    l0 = _log_ms(mean_squares(r0, mask), floor)
    l1 = _log_ms(mean_squares(r1, mask), floor)
    lam = float(sum(n_eff[s] * (l0[s] - l1[s]) for s in SIGNALS))
    return lam, float(sum(n_eff.values()))


def explaining_signals(structure: Mapping[str, Any]) -> list[str]:
    """The signals an effect must explain: the most structured one
    (:func:`etid.diagnose.residuals.most_structured`), every signal when none is structured.
    ``structure``: per signal, anything with ``structured`` and ``excess``."""
    top = most_structured(structure)
    return [top] if top is not None else list(SIGNALS)


def explained_share(before: Fit, after: Fit, mask: np.ndarray, structured: Sequence[str]) -> float:
    """The largest share of squared residual ``after`` removes from the signals
    ``structured`` (the most structured one; every signal when none is)."""
    m0 = mean_squares(before.residuals, mask)
    m1 = mean_squares(after.residuals, mask)
    shares = [(m0[s] - m1[s]) / m0[s] for s in structured if m0[s] > 0]
    return float(max(shares)) if shares else 0.0


def score(
    effect_id: str,
    before: Fit,
    after: Fit,
    df: int,
    floor: Mapping[str, float],
    structured: Sequence[str],
    signature: float,
) -> Score:
    """The evidence for ``after`` (a candidate's refit) over ``before``."""
    ev = after.evaluator
    lam, n_eff = likelihood_ratio(before, after, ev.fit_mask, floor)
    held, _ = likelihood_ratio(before, after, ~ev.fit_mask, floor)
    k = max(df, 1)
    p = float(stats.chi2.sf(max(lam, 0.0), k))
    dbic = lam - k * float(np.log(max(n_eff, 2.0)))
    new = {n: after.values[n] for n in after.values if n not in before.values}
    for n in LIBRARY[effect_id].parameter_names:
        if n in after.values:
            new[n] = after.values[n]
    return Score(
        effect_id,
        k,
        lam,
        p,
        dbic,
        held,
        signature,
        explained_share(before, after, ev.fit_mask, structured),
        n_eff,
        new,
        m2ll=after.m2ll,
    )


def mark_significant(scores: list[Score], alpha: float = ALPHA) -> None:
    """Bonferroni over the candidates of the round; ΔBIC > 0; held-out not worse."""
    a = alpha / max(len(scores), 1)
    for s in scores:
        trial_ok = s.held_out_trial is None or s.held_out_trial >= 0.0
        s.significant = bool(s.p_value < a and s.delta_bic > 0.0 and s.held_out >= 0.0 and trial_ok)


def rank(scores: list[Score]) -> list[Score]:
    """Significant first, then by ΔBIC; near ties (< TIE_BIC) by the signature match."""

    def key(s: Score) -> tuple:
        return (not s.significant, -round(s.delta_bic / TIE_BIC), -s.signature, -s.delta_bic)

    return sorted(scores, key=key)


# ---- the predicted signature (score-test direction) -------------------------------------------
def signatures(
    current: Fit,
    candidates: Mapping[str, tuple[ModelSpec, dict[str, float]]],
    floor: Mapping[str, float],
) -> dict[str, float]:
    """|cos| between the current residual and each candidate's predicted signature: the
    change of the readings when the candidate's parameters step from off to their probe
    values at the current optimum, less what the current parameters can absorb (projected
    on their Jacobian's span), in noise units on the fitted samples."""
    ev = current.evaluator
    w = ev.fit_mask
    ms = mean_squares(current.residuals, w)
    sig = {s: float(np.sqrt(max(ms[s], floor[s] ** 2))) for s in SIGNALS}
    r0, J = jacobian(ev, current.z, sig)
    base = np.concatenate([current.pred.y[s][0][w] / sig[s] for s in SIGNALS])
    out: dict[str, float] = {}
    Q = None
    if J.shape[1]:
        keep = np.linalg.norm(J, axis=0) > 0
        Q, _ = np.linalg.qr(J[:, keep]) if keep.any() else (None, None)
    for eid, (spec, probe) in candidates.items():
        ev_c = Evaluator(ev.problem, spec, w)
        values = {**current.values, **probe}
        pred = ev_c.predict_values([values])
        d = np.concatenate([pred.y[s][0][w] / sig[s] for s in SIGNALS]) - base
        if Q is not None:
            d = d - Q @ (Q.T @ d)
        nd, nr = float(np.linalg.norm(d)), float(np.linalg.norm(r0))
        out[eid] = abs(float(np.dot(r0, d))) / (nd * nr) if nd > 0 and nr > 0 else 0.0
    return out


def probe_values(e: Effect, spec: ModelSpec, current: Mapping[str, float]) -> dict[str, float]:
    """The effect's parameters at a first step from off: its first refit start (or 20 % of
    the bound span above off) for a new parameter."""
    out = {}
    for f in e.frees:
        lo, hi = spec.bound(f.name)
        starts = spec.starts.get(f.name, ())
        if starts:
            out[f.name] = float(starts[0])
        elif f.name not in current:
            out[f.name] = float(lo + 0.2 * (hi - lo))
    return out
