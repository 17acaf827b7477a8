"""Reading and validating recordings in the lab's CSV format.

A *trial* is one recorded run of the rig. :func:`load_trial` finds a trial of the manifest
(``experiments/trials.toml``) by id, alias or hash and reads its file from the data folder;
:func:`read_recording` reads any CSV in the lab's format. Both return a :class:`Trial` whose
``data`` is a tidy, SI-unit table with the columns :data:`etid.constants.TRIAL_COLUMNS`:

==================  ======================  ==============================================
column              from the lab's column   conversion
==================  ======================  ==============================================
``t_s``             ``time_sec``            s
``P_gauge_Pa``      ``press_psi_1``         psi gauge × ``PA_PER_PSI`` → Pa gauge
``flow_m3_s``       ``flow_lpm_1``          L/min × ``M3_S_PER_LPM`` → m³/s, *as logged*
``L_reel_m``        ``reel_lin_mm_1``       mm / 1000 → m
``L_dot_reel_m_s``  ``reel_lin_mm_2``       mm/s / 1000 → m/s (NaN if the column is absent)
``tip_m``           ``tof_pos_mm_1``        mm / 1000 → m (NaN if the column is absent)
``theta_reel_rad``  ``reel_radians_1``      rad (NaN if the column is absent)
==================  ======================  ==============================================

The flow is never rescaled on loading (the May 2024 files read about ten times low; the fit
estimates the sensor gain within ``TrialInfo.flow_gain_prior``). Every problem with a file
is raised as a one-line :class:`~etid.errors.EtidError`
``<file name>: <where> <what> (expected <what>)``.
"""

from __future__ import annotations

import csv
import difflib
import hashlib
import io
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from etid.constants import (
    DEMO_TRIAL,
    FLOW,
    KIND_EVERSION,
    L_DOT_REEL,
    L_REEL,
    M3_S_PER_LPM,
    P_GAUGE,
    PA_PER_PSI,
    RAW_NUMERIC_COLUMNS,
    RAW_TEXT_COLUMNS,
    THETA_REEL,
    TIP,
    TRIAL_COLUMNS,
    T,
)
from etid.data.layout import data_layout
from etid.data.manifest import (
    TrialInfo,
    find_trial_id,
    manifest_path,
    read_manifest,
    resolve_trial_id,
)
from etid.data.rig import load_rig, manifest_rig
from etid.data.trial import Trial
from etid.errors import EtidError

# ---- local constants -------------------------------------------------------------------------
REQUIRED_COLUMNS = ("time_sec", "press_psi_1", "flow_lpm_1", "reel_lin_mm_1")
"""Columns a recording must have."""

OPTIONAL_COLUMNS = ("reel_lin_mm_2", "tof_pos_mm_1", "reel_radians_1", "supply_psi")
"""Columns that are used when present (and then must hold finite numbers)."""

MIN_SAMPLES = 10
"""Fewest samples a recording may have."""

MAX_ABS_PSI = 60.0
"""Largest plausible |gauge pressure| of the rig, psi; larger values are taken as Pa or kPa."""

MIN_GAUGE_PSI = -3.0
"""Lowest plausible gauge pressure, psi (the housing never runs at a vacuum)."""

MIN_ABSOLUTE_PSI = 13.0
"""A pressure column that never drops below this (psi) looks like absolute, not gauge."""

MAX_ABS_LPM = 500.0
"""Largest plausible |flow|, L/min (the sensors read 0-20 L/min)."""

MAX_SECONDS = 600.0
"""A recording longer than this, with a mean interval above 1, is taken as milliseconds."""

MAX_METRES_MM = 3.0
"""A moving reel length whose |values| and range stay below this looks like metres, not mm."""

USER_FLOW_GAIN_PRIOR = (0.03, 3.0)
"""Prior range of the flow-sensor gain for a recording that is not in the manifest."""

USER_FLOW_LOGGING = "unknown (user file): gain fitted"
USER_CAMPAIGN = "user"

_EXPECTED_HEADER = "the lab's CSV header: " + ", ".join(REQUIRED_COLUMNS) + ", ..."
_KNOWN_COLUMNS = frozenset(RAW_NUMERIC_COLUMNS) | frozenset(RAW_TEXT_COLUMNS)
_NA_WORDS = frozenset({"nan", "-nan", "+nan", "na", "n/a", "null", "none", "#n/a"})


# ---- reading and validating the lab's CSV format ---------------------------------------------
def _fail(fname: str, message: str) -> EtidError:
    return EtidError(f"{fname}: {message}")


def _big(x: float) -> str:
    """A magnitude to two significant figures with thousands separators (8,300)."""
    r = float(f"{x:.2g}")
    return f"{r:,.0f}" if abs(r) >= 100 else f"{r:g}"


def _decode(fname: str, raw: bytes) -> str:
    if not raw.strip():
        raise _fail(
            fname, "file is empty: no samples (expected the lab's CSV header and data rows)"
        )
    if b"\x00" in raw:
        raise _fail(fname, "binary file, not a CSV (expected a comma-separated text file)")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")  # old exports; any non-numeric cell is reported later


def _header(fname: str, text: str) -> list[str]:
    first = text.lstrip("\r\n").splitlines()[0]
    if "," not in first:
        raise _fail(
            fname,
            f"line 1 has no commas: {first[:40]!r} (expected a comma-separated CSV with "
            f"{_EXPECTED_HEADER})",
        )
    cols = next(csv.reader([first]))
    seen: set[str] = set()
    for col in cols:
        if col in seen and col in _KNOWN_COLUMNS:
            raise _fail(fname, f"column '{col}' appears twice in the header (expected once)")
        seen.add(col)
    return cols


def _suggest(missing: str, header: Sequence[str]) -> str | None:
    """A header column that looks like a renamed ``missing`` column, if any."""
    candidates = [c for c in header if c not in _KNOWN_COLUMNS]

    def canon(s: str) -> str:
        return re.sub(r"[\s\-.]+", "_", s.strip()).casefold()

    for c in candidates:
        if canon(c) == canon(missing):
            return c
    close = difflib.get_close_matches(missing, candidates, n=1, cutoff=0.75)
    if close:
        return close[0]
    lowered = {c.casefold(): c for c in candidates}
    close = difflib.get_close_matches(missing.casefold(), list(lowered), n=1, cutoff=0.75)
    return lowered[close[0]] if close else None


def _parse(fname: str, text: str) -> tuple[pd.DataFrame, np.ndarray]:
    """The table as strings, without blank lines, and each row's 1-based line number."""
    body = text.lstrip("\r\n")
    lead_lines = text[: len(text) - len(body)].count("\n")
    try:
        df = pd.read_csv(
            io.StringIO(body),
            dtype=str,
            na_filter=False,
            skip_blank_lines=False,
            engine="c",
        )
    except pd.errors.EmptyDataError:
        raise _fail(fname, "file is empty: no samples (expected the lab's CSV header)") from None
    except (pd.errors.ParserError, ValueError) as exc:
        msg = " ".join(str(exc).split()).replace("Error tokenizing data. C error: ", "")
        raise _fail(fname, f"not a readable CSV: {msg} (expected {_EXPECTED_HEADER})") from None
    lines = np.arange(len(df)) + 2 + lead_lines
    if len(df):
        blank = df.apply(lambda c: c.str.strip() == "").all(axis=1).to_numpy()
        df = df.loc[~blank].reset_index(drop=True)
        lines = lines[~blank]
    return df, lines


def _numbers(fname: str, strings: pd.Series, col: str, lines: np.ndarray) -> np.ndarray:
    """A column of strings as finite float64, or an error naming the first bad row."""
    raw = strings.to_numpy(dtype=object)
    try:
        values = np.array(raw, dtype=np.float64)
    except ValueError:
        for i, s in enumerate(raw):
            try:
                float(s)
            except ValueError:
                what = "empty" if not str(s).strip() else f"text {str(s)[:30]!r}"
                if str(s).strip().casefold() in _NA_WORDS:
                    what = f"missing value {str(s).strip()!r}"
                raise _fail(
                    fname, f"row {lines[i]}, column '{col}': {what} (expected a finite number)"
                ) from None
        raise  # pragma: no cover - some cell must have failed
    bad = ~np.isfinite(values)
    if bad.any():
        i = int(np.argmax(bad))
        v = values[i]
        what = "NaN" if np.isnan(v) else ("inf" if v > 0 else "-inf")
        raise _fail(fname, f"row {lines[i]}, column '{col}': {what} (expected a finite number)")
    return values


def _check_units(fname: str, cols: dict[str, np.ndarray], lines: np.ndarray) -> None:
    t = cols["time_sec"]
    steps = np.diff(t)
    if steps.size and (steps <= 0).any():
        i = int(np.argmax(steps <= 0)) + 1
        raise _fail(
            fname,
            f"row {lines[i]}, column 'time_sec': {float(t[i])!r} s is not after the previous "
            f"sample's {float(t[i - 1])!r} s (expected strictly increasing time)",
        )
    duration = float(t[-1] - t[0])
    mean_dt = duration / (len(t) - 1)
    if duration > MAX_SECONDS and mean_dt > 1.0:
        raise _fail(
            fname,
            f"column 'time_sec' spans {_big(duration)} with a mean interval of {_big(mean_dt)}: "
            "looks like milliseconds (expected seconds)",
        )

    p = cols["press_psi_1"]
    p_max = float(np.abs(p).max())
    if p_max > MAX_ABS_PSI:
        unit = "kPa" if p_max < 2000.0 else "Pa"
        raise _fail(
            fname,
            f"column 'press_psi_1' values up to {_big(p_max)} look like {unit} "
            f"(expected psi gauge, |p| below about {MAX_ABS_PSI:g})",
        )
    if float(p.min()) >= MIN_ABSOLUTE_PSI:
        raise _fail(
            fname,
            f"column 'press_psi_1' never drops below {float(p.min()):.3g} psi: looks like "
            "absolute pressure (expected psi gauge, about 0 at rest)",
        )
    if float(p.min()) < MIN_GAUGE_PSI:
        i = int(np.argmax(p < MIN_GAUGE_PSI))
        raise _fail(
            fname,
            f"row {lines[i]}, column 'press_psi_1': {p[i]:.3g} psi (expected gauge psi "
            f">= about 0, not below {MIN_GAUGE_PSI:g})",
        )

    q_max = float(np.abs(cols["flow_lpm_1"]).max())
    if q_max > MAX_ABS_LPM:
        raise _fail(
            fname,
            f"column 'flow_lpm_1' values up to {_big(q_max)} look like mL/min or another "
            f"unit (expected L/min, below about {MAX_ABS_LPM:g})",
        )

    length = cols["reel_lin_mm_1"]
    span = float(np.ptp(length))
    if 0 < span < MAX_METRES_MM and float(np.abs(length).max()) < MAX_METRES_MM:
        raise _fail(
            fname,
            f"column 'reel_lin_mm_1' values between {float(length.min()):.3g} and "
            f"{float(length.max()):.3g} look like metres (expected mm)",
        )


def _first_text(df: pd.DataFrame, col: str) -> str | None:
    if col not in df.columns:
        return None
    values = [s.strip() for s in df[col] if s.strip()]
    return values[0] if values else None


def _user_info(
    trial_id: str, path: Path, df: pd.DataFrame, supply: np.ndarray | None, sha256: str
) -> TrialInfo:
    stem = path.stem
    tube = re.search(r"tube-?(\d+)", stem, re.IGNORECASE)
    trial = re.search(r"trial-?(\d+)", stem, re.IGNORECASE)
    return TrialInfo(
        id=trial_id,
        file=None,
        hash=_first_text(df, "hash") or sha256[:8],
        kind=KIND_EVERSION,
        campaign=USER_CAMPAIGN,
        tube=int(tube.group(1)) if tube else None,
        trial=int(trial.group(1)) if trial else None,
        inertia=_first_text(df, "inertia_level"),
        friction=_first_text(df, "fric_level"),
        supply_psi=float(supply[0]) if supply is not None else None,
        flow_logging=USER_FLOW_LOGGING,
        flow_gain_prior=USER_FLOW_GAIN_PRIOR,
        aliases=(),
    )


def _manifest_info_for(path: Path, trial_id: str | None) -> TrialInfo | None:
    manifest = read_manifest(manifest_path())
    if trial_id is not None:
        tid = find_trial_id(trial_id)
        return manifest.get(tid) if tid else None
    for info in manifest.values():
        if path.name in {Path(f).name for f in (info.file, info.upstream) if f}:
            return info
    return None


def read_recording(
    path: str | Path,
    *,
    rig: str | Path | None = None,
    trial_id: str | None = None,
) -> Trial:
    """Read and validate a CSV in the lab's format.

    Args:
        path: the CSV file (``time_sec, press_psi_1, flow_lpm_1, reel_lin_mm_1, ...``).
        rig: a rig description (``.toml``/``.json``, see :func:`load_rig`); by default the
            known parameters of ``experiments/rig.toml`` for manifest trials, none for
            other files.
        trial_id: id to give the trial; a manifest id/alias/hash takes that trial's
            :class:`TrialInfo`. By default a file named like a manifest file is that
            trial, any other file is a user trial named after the file stem.

    Returns:
        The trial, with tidy SI data (see the module docstring) and the file's SHA-256.

    Raises:
        EtidError: the file is missing, empty, not a CSV, lacks a required column, has a
            non-numeric/NaN/inf value in a used column, non-increasing time, fewer than
            ``MIN_SAMPLES`` samples or values in the wrong units. The one-line message
            names the file, the row (1-based line of the file, header = 1) and column.
    """
    path = Path(path)
    fname = path.name or str(path)
    if not path.exists():
        raise _fail(fname, f"not found at {path} (expected a CSV file in the lab's format)")
    if not path.is_file():
        raise _fail(fname, f"{path} is not a file (expected a CSV file in the lab's format)")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise _fail(fname, f"cannot be read: {exc.strerror} (expected a readable file)") from None
    sha256 = hashlib.sha256(raw).hexdigest()
    text = _decode(fname, raw)
    header = _header(fname, text)
    df, lines = _parse(fname, text)

    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        hints = [(m, _suggest(m, header)) for m in missing]
        names = ", ".join(f"'{m}'" for m in missing)
        noun = "column" if len(missing) == 1 else "columns"
        did_you_mean = "; ".join(f"did you mean {h!r} for '{m}'?" for m, h in hints if h)
        if len(missing) == 1 and hints[0][1]:
            did_you_mean = f"did you mean {hints[0][1]!r}?"
        raise _fail(
            fname,
            f"{noun} {names} missing"
            + (f", {did_you_mean}" if did_you_mean else "")
            + f" (expected {_EXPECTED_HEADER})",
        )
    if len(df) == 0:
        raise _fail(fname, "header only: no samples (expected data rows below the header)")
    if len(df) < MIN_SAMPLES:
        raise _fail(fname, f"only {len(df)} samples (expected at least {MIN_SAMPLES} data rows)")

    used = [*REQUIRED_COLUMNS, *(c for c in OPTIONAL_COLUMNS if c in df.columns)]
    cols = {c: _numbers(fname, df[c], c, lines) for c in used}
    _check_units(fname, cols, lines)

    nan = np.full(len(df), np.nan)
    data = pd.DataFrame(
        {
            T: cols["time_sec"],
            P_GAUGE: cols["press_psi_1"] * PA_PER_PSI,
            FLOW: cols["flow_lpm_1"] * M3_S_PER_LPM,
            L_REEL: cols["reel_lin_mm_1"] / 1000.0,
            L_DOT_REEL: cols["reel_lin_mm_2"] / 1000.0 if "reel_lin_mm_2" in cols else nan,
            TIP: cols["tof_pos_mm_1"] / 1000.0 if "tof_pos_mm_1" in cols else nan.copy(),
            THETA_REEL: cols["reel_radians_1"] if "reel_radians_1" in cols else nan.copy(),
        },
        columns=list(TRIAL_COLUMNS),
        dtype=np.float64,
    )

    info = _manifest_info_for(path, trial_id)
    if info is None:
        info = _user_info(trial_id or path.stem, path, df, cols.get("supply_psi"), sha256)
        known = load_rig(rig) if rig is not None else {}
    else:
        known = load_rig(rig) if rig is not None else manifest_rig()
    return Trial(id=info.id, data=data, info=info, path=path, sha256=sha256, rig=known)


def check_recording(path: str | Path, rig: str | Path | None = None) -> str:
    """Validate a recording and return its :meth:`Trial.summary` (``etid check FILE.csv``).

    Raises:
        EtidError: as :func:`read_recording`.
    """
    return read_recording(path, rig=rig).summary()


def load_recorded_trial(name: str, data_dir: str | Path | None = None) -> Trial:
    """A recorded trial of the manifest (by id, alias or hash), read from the data folder.

    The built-in synthetic ``demo`` is not a recording: :func:`etid.trials.load_trial` gives it.

    Args:
        name: trial id, hash or alias (see :func:`~etid.data.manifest.resolve_trial_id`).
        data_dir: the data folder (``--data-dir``), in etid's layout or a clone of evtMod;
            default ``$ETID_DATA_DIR``, ``../shared/data/evtmod`` or where ``etid data fetch``
            put the files (see :func:`etid.paths.data_dir`, :mod:`etid.data.layout`).

    Raises:
        EtidError: unknown name, data folder or file missing, or an invalid file.
    """
    tid = resolve_trial_id(name)
    if tid == DEMO_TRIAL:
        raise EtidError(
            f"trial {DEMO_TRIAL!r} is built in, not recorded: load it with etid.trials.load_trial"
        )
    info = read_manifest(manifest_path())[tid]
    assert info.file is not None  # every manifest entry has a file
    path = data_layout(data_dir).find(info.file, f"the recording of trial {tid}")
    return read_recording(path, trial_id=tid)
