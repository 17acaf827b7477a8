"""The trial: one recorded (or synthetic) run as tidy SI samples plus what is known about it."""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from etid.constants import (
    FLOW,
    L_REEL,
    M3_S_PER_LPM,
    P_GAUGE,
    PA_PER_PSI,
    TIP,
    TRIAL_COLUMNS,
    T,
)
from etid.data.manifest import TrialInfo
from etid.errors import EtidError


def data_sha256(data: pd.DataFrame) -> str:
    """Hex SHA-256 of a tidy trial table (column names and float64 values, in order).

    Used as :attr:`Trial.sha256` of synthetic trials, which have no file.
    """
    h = hashlib.sha256()
    for col in TRIAL_COLUMNS:
        h.update(col.encode())
        values = np.ascontiguousarray(data[col].to_numpy(dtype=np.float64))
        h.update(values.tobytes())
    return h.hexdigest()


def _range(values: np.ndarray, scale: float, fmt: str) -> str:
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return "not recorded"
    lo, hi = float(finite.min()) * scale, float(finite.max()) * scale
    return f"{lo:{fmt}} to {hi:{fmt}}"


@dataclass(frozen=True, eq=False)
class Trial:
    """One recorded (or synthetic) run: tidy SI samples plus what is known about it.

    Attributes:
        id: the trial id (manifest id, file stem, or ``demo``).
        data: tidy table with exactly the columns ``TRIAL_COLUMNS`` (float64, SI units:
            s, Pa gauge, m³/s as logged, m, m/s, m, rad), one row per sample.
        info: the trial's :class:`TrialInfo`.
        path: the file it was read from (None for synthetic trials).
        sha256: hex SHA-256 of the file's bytes; for synthetic trials (left empty) the
            digest of the data (:func:`data_sha256`).
        rig: known rig parameters that apply, {name: SI value}.
        warnings: what looked implausible in the recording but was accepted, one line each
            (``etid check`` prints them; loading logs them).

    Comparison is by identity (the table is not hashable).
    """

    id: str
    data: pd.DataFrame
    info: TrialInfo
    path: Path | None = None
    sha256: str = ""
    rig: dict[str, float] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        missing = [c for c in TRIAL_COLUMNS if c not in self.data.columns]
        if missing:
            raise ValueError(f"Trial {self.id!r}: data lacks columns {missing}")
        if not self.sha256:
            object.__setattr__(self, "sha256", data_sha256(self.data))

    @property
    def t_end_s(self) -> float:
        """Time of the last sample, s."""
        return float(self.data[T].iloc[-1])

    @property
    def n_samples(self) -> int:
        """Number of samples."""
        return len(self.data)

    def window(self, t_end_s: float | None) -> Trial:
        """A new trial restricted to the samples with ``t <= t_end_s`` (s); None: all.

        Raises:
            EtidError: ``t_end_s`` is not finite or keeps fewer than 2 samples.
        """
        if t_end_s is None:
            return self
        t_end = float(t_end_s)
        t = self.data[T].to_numpy()
        keep = t <= t_end
        if not math.isfinite(t_end) or int(keep.sum()) < 2:
            raise EtidError(
                f"trial {self.id}: window t <= {t_end_s} s keeps {int(keep.sum())} samples "
                f"(expected a finite end time after t = {t[min(1, len(t) - 1)]:.3g} s)"
            )
        data = self.data.loc[keep].reset_index(drop=True)
        return Trial(
            id=self.id,
            data=data,
            info=self.info,
            path=self.path,
            sha256=self.sha256,
            rig=dict(self.rig),
            warnings=self.warnings,
        )

    def summary(self) -> str:
        """Multi-line human-readable summary (what ``etid check`` prints)."""
        info, d = self.info, self.data
        t = d[T].to_numpy()
        dt = np.diff(t)
        aliases = [a for a in info.aliases if a != info.hash]
        if self.path is not None:
            file = str(self.path)
        else:
            file = info.file or "(none: synthetic)"
        parts = [
            f"campaign {info.campaign}",
            f"tube {info.tube}" if info.tube is not None else None,
            f"trial {info.trial}" if info.trial is not None else None,
            f"inertia {info.inertia}" if info.inertia else None,
            f"friction {info.friction}" if info.friction else None,
        ]
        kind = f"{info.kind} ({', '.join(p for p in parts if p)})"
        if dt.size:
            interval = (
                f"mean sample interval {dt.mean() * 1e3:.1f} ms "
                f"(min {dt.min() * 1e3:.1f}, max {dt.max() * 1e3:.1f} ms)"
            )
        else:
            interval = "mean sample interval n/a"
        if info.supply_psi is not None:
            kpa = info.supply_psi * PA_PER_PSI / 1e3
            supply = f"{info.supply_psi:.3f} psi gauge ({kpa:.2f} kPa)"
        else:
            supply = "not recorded"
        rig = (
            f"{len(self.rig)} known parameters ({', '.join(sorted(self.rig))})"
            if self.rig
            else "none given (parameter registry defaults)"
        )
        lines = [
            f"trial:        {self.id}" + (f"  (aliases: {'; '.join(aliases)})" if aliases else ""),
            f"file:         {file}",
            f"sha256:       {self.sha256}",
            f"hash:         {info.hash}",
            f"kind:         {kind}",
            f"samples:      {len(d)} over {t[-1] - t[0]:.3f} s (t = {t[0]:.3f} to {t[-1]:.3f} s)",
            f"interval:     {interval}",
            f"pressure:     {_range(d[P_GAUGE].to_numpy(), 1e-3, '.2f')} kPa gauge",
            f"flow:         {_range(d[FLOW].to_numpy(), 1 / M3_S_PER_LPM, '.3f')} L/min as logged",
            f"reel length:  {_range(d[L_REEL].to_numpy(), 1e3, '.1f')} mm",
            f"tip (ToF):    {_range(d[TIP].to_numpy(), 1e3, '.1f')} mm",
            f"supply:       {supply}",
            f"flow logging: {info.flow_logging}",
            f"flow gain:    prior {info.flow_gain_prior[0]:g} to {info.flow_gain_prior[1]:g} "
            "(logged / true flow, fitted)",
            f"rig:          {rig}",
        ]
        lines += [f"warning:      {w}" for w in self.warnings]
        return "\n".join(lines)
