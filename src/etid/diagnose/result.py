"""The saved diagnosis (``fits/<trial>.diagnose.json``) and its machine summary (``--json``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import pandas as pd

from etid.fitting.result import SavedResult

SCHEMA = "etid.diagnose"
SCHEMA_VERSION = 1


@dataclass
class DiagnoseResult(SavedResult):
    """One trial's diagnosis.

    ``verdict``: an effect id, ``unexplained`` or ``none``; ``selected``: the effects chosen by
    forward selection, each with its parameters, 95 % intervals, shrink per signal (RMSE
    after / before, fitted and held-out samples) and score; ``located``: the largest
    structured part left (signal, time and length range, mode, phase), ``located_words``;
    ``ranking``: the first round's candidates, best first; ``rounds``: every round's;
    ``rmse``: per signal (kPa, L/min as logged, mm) of the baseline and the final model on
    fitted and held-out samples; ``phases``: the same per phase; ``words``: each signal's
    residual in words; ``structure``: block-test statistics; ``hint``: a sparse regression of
    what is left (a hint, not a diagnosis); the specs, values, settings and provenance.
    """

    SCHEMA: ClassVar[str] = SCHEMA
    SCHEMA_VERSION: ClassVar[int] = SCHEMA_VERSION
    WHAT: ClassVar[str] = "etid diagnosis"

    trial_id: str
    data_sha256: str
    data_file: str | None
    verdict: str
    selected: list[dict[str, Any]]
    located: dict[str, Any] | None
    located_words: str
    ranking: list[dict[str, Any]]
    rounds: list[list[dict[str, Any]]]
    rmse: dict[str, dict[str, float]]
    phases: list[dict[str, Any]]
    words: dict[str, dict[str, str]]
    structure: dict[str, dict[str, dict[str, Any]]]
    hint: dict[str, Any] | None
    baseline: dict[str, Any]
    final_model: dict[str, Any]
    baseline_values: dict[str, float]
    final_values: dict[str, float]
    known: dict[str, float]
    settings: dict[str, Any]
    wall_time_s: float
    version: dict[str, Any]
    created: str
    benchmark: dict[str, Any] = field(default_factory=dict)
    frames: dict[str, pd.DataFrame] = field(default_factory=dict)
    """Per-sample residuals of the baseline and the final model (t, L, phase, mode, fitted,
    each signal's data, model and residual, SI units), for the figures: not saved (the file
    holds no copy of the lab's data)."""

    def to_dict(self) -> dict[str, Any]:
        frames, self.frames = self.frames, {}
        try:
            return super().to_dict()
        finally:
            self.frames = frames

    def summary(self) -> dict[str, Any]:
        """The issue's machine schema (``etid diagnose --json``)."""
        return {
            "trial": self.trial_id,
            "verdict": self.verdict,
            "selected": [
                {
                    "effect": s["effect"],
                    "parameters": s["parameters"],
                    "interval": s["interval"],
                    "shrink": s["shrink"],
                }
                for s in self.selected
            ],
            "located": self.located,
            "ranking": self.ranking,
            "rmse": self.rmse,
        }

    def text(self) -> str:
        """A report for people."""
        lines = [f"[[etid diagnose: {self.trial_id}]]", f"  verdict   {self.verdict}"]
        for s in self.selected:
            iv = ", ".join(
                f"{k} = {s['parameters'].get(k, float('nan')):.4g} [{lo:.4g}, {hi:.4g}]"
                for k, (lo, hi) in s["interval"].items()
            )
            sh = ", ".join(f"{k} ×{v:.2f}" for k, v in s["shrink"].items())
            lines.append(f"  selected  {s['effect']}: {iv or '(option switch)'}; RMSE {sh}")
        if self.located:
            lines.append(f"  located   {self.located_words}")
        lines.append("[[baseline residual]]")
        for k, w in self.words["baseline"].items():
            lines.append(f"  {k:8s} {w}")
        lines.append("[[RMSE: pressure kPa, flow L/min as logged, length mm]]")
        for k, r in self.rmse.items():
            lines.append(f"  {k:18s} {r['pressure']:8.3f} {r['flow']:8.4f} {r['length']:8.2f}")
        lines.append("[[ranking, first round: effect, ΔBIC, p, held-out Λ, signature]]")
        for r in self.ranking[:8]:
            mark = "*" if r["significant"] else " "
            lines.append(
                f" {mark}{r['effect']:24s} {r['score']:9.1f} {r['p_value']:9.2g} "
                f"{r['held_out']:8.1f} {r['signature']:6.2f}"
            )
        if self.hint:
            lines.append(f"[[hint (sparse regression, not a diagnosis)]] {self.hint['text']}")
        lines.append(f"  wall time {self.wall_time_s:.0f} s")
        return "\n".join(lines)
