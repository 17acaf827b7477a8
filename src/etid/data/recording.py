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

Beyond the format, the content must be plausible for the rig: values in the wrong unit
(milliseconds, kPa or Pa in the psi column, a gauge pressure far above the supply's, metres in
the mm column), a reel length beyond 10 m, a recording shorter than 0.1 s, or nothing recorded
at all (pressure, flow and length all constant) are refused. What is odd but usable is kept
and said in a warning (:attr:`Trial.warnings`, logged on loading and printed by ``etid
check``): a constant signal, and a time axis that does not start at 0, which is **shifted** so
that the first sample is at t = 0 (etid's time origin; the warning gives the shift).

A file is a trial of the manifest only when it *is* that trial's recording in the data folder;
any other file, whatever its name, is a user trial with the id ``user-<stem>-<sha256[:8]>``, so
it never takes a recorded trial's (or ``demo``'s) identity.
"""

from __future__ import annotations

import csv
import difflib
import hashlib
import io
import logging
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from etid._io import os_error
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
    USER_ID_PREFIX,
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

MAX_LENGTH_MM = 10_000.0
"""Largest plausible |reel length| or |tip distance|, mm (10 m; the tubes are below 1 m)."""

MAX_SPEED_MM_S = 100_000.0
"""Largest plausible |reel speed|, mm/s (100 m/s)."""

MIN_DURATION_S = 0.1
"""Shortest plausible recording, s."""

MAX_START_S = 1.0
"""A time axis starting after this (s), or before 0, is shifted to start at 0."""

SUPPLY_FACTOR, SUPPLY_MARGIN_PSI = 2.0, 3.0
"""The housing's gauge pressure stays below SUPPLY_FACTOR × supply + SUPPLY_MARGIN_PSI (the
lab's fills overshoot their regulator by up to 35 %); more looks like kPa in the psi column."""

USER_FLOW_GAIN_PRIOR = (0.03, 3.0)
"""Prior range of the flow-sensor gain for a recording that is not in the manifest."""

USER_FLOW_LOGGING = "unknown (user file): gain fitted"
USER_CAMPAIGN = "user"

log = logging.getLogger(__name__)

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


def _duration(seconds: float) -> str:
    """A duration with its unit: 5.5 µs, 3.2 ms, 12 s."""
    if seconds < 1e-3:
        return f"{seconds * 1e6:.3g} µs"
    if seconds < 1.0:
        return f"{seconds * 1e3:.3g} ms"
    return f"{seconds:.4g} s"


def _check_content(fname: str, cols: dict[str, np.ndarray], lines: np.ndarray) -> None:
    """Refuse content the rig cannot have recorded (after :func:`_check_units`)."""
    t = cols["time_sec"]
    duration = float(t[-1] - t[0])
    if duration < MIN_DURATION_S:
        raise _fail(
            fname,
            f"column 'time_sec' spans {_duration(duration)} over {len(t)} samples (expected "
            f"seconds: a recording of at least {MIN_DURATION_S:g} s)",
        )
    for col, limit, unit in (
        ("reel_lin_mm_1", MAX_LENGTH_MM, "mm"),
        ("tof_pos_mm_1", MAX_LENGTH_MM, "mm"),
        ("reel_lin_mm_2", MAX_SPEED_MM_S, "mm/s"),
    ):
        if col not in cols:
            continue
        v = cols[col]
        i = int(np.argmax(np.abs(v)))
        if abs(float(v[i])) > limit:
            raise _fail(
                fname,
                f"row {lines[i]}, column '{col}': {float(v[i]):.3g} {unit} (expected |value| "
                f"below {_big(limit)} {unit}: the rig's tubes are shorter than 1 m)",
            )
    if "supply_psi" in cols:
        supply = cols["supply_psi"]
        s_max = float(np.abs(supply).max())
        if s_max > MAX_ABS_PSI:
            raise _fail(
                fname,
                f"column 'supply_psi' values up to {_big(s_max)} look like kPa or Pa "
                f"(expected psi gauge, below about {MAX_ABS_PSI:g})",
            )
        if float(supply.min()) < 0:
            i = int(np.argmin(supply))
            raise _fail(
                fname,
                f"row {lines[i]}, column 'supply_psi': {float(supply[i]):.3g} psi (expected "
                "the regulator's gauge pressure, ≥ 0)",
            )
        p = cols["press_psi_1"]
        limit = SUPPLY_FACTOR * s_max + SUPPLY_MARGIN_PSI
        i = int(np.argmax(p))
        if s_max > 0 and float(p[i]) > limit:
            raise _fail(
                fname,
                f"row {lines[i]}, column 'press_psi_1': {float(p[i]):.3g} psi, far above what "
                f"the supply of {s_max:.3g} psi (column 'supply_psi') can give (about "
                f"{limit:.3g} psi at most): looks like kPa, or the supply is wrong (expected "
                "psi gauge)",
            )
    signals = {"press_psi_1": "psi", "flow_lpm_1": "L/min", "reel_lin_mm_1": "mm"}
    if all(float(np.ptp(cols[c])) == 0.0 for c in signals):
        values = ", ".join(f"{c} = {float(cols[c][0]):g} {u}" for c, u in signals.items())
        raise _fail(
            fname,
            f"pressure, flow and reel length are constant ({values}): nothing was recorded "
            "(expected a run of the rig)",
        )


def _content_warnings(cols: dict[str, np.ndarray], kind: str) -> list[str]:
    """What is odd but usable: constant signals, a time axis that does not start at 0."""
    out = []
    names = {"press_psi_1": ("pressure", "psi"), "flow_lpm_1": ("flow", "L/min")}
    if kind == KIND_EVERSION:
        names["reel_lin_mm_1"] = ("reel length", "mm")
    for col, (what, unit) in names.items():
        v = cols[col]
        if float(np.ptp(v)) == 0.0:
            out.append(
                f"column '{col}' is constant at {float(v[0]):g} {unit}: the {what} never "
                "changes, so a fit has nothing of it to match"
            )
    t0 = float(cols["time_sec"][0])
    if t0 < 0 or t0 > MAX_START_S:
        out.append(
            f"column 'time_sec' starts at {t0:.6g} s: shifted by {-t0:+.6g} s so that the "
            "recording starts at t = 0 (etid's time origin)"
        )
    return out


def user_trial_id(path: Path, sha256: str) -> str:
    """The id of a user's recording: ``user-<file stem>-<first 8 hex digits of its sha256>``
    (never a manifest id, alias or ``demo``)."""
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", path.stem).strip("_.") or "file"
    return f"{USER_ID_PREFIX}{stem}-{sha256[:8]}"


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


def manifest_file(info: TrialInfo, data_dir: str | Path | None = None) -> Path | None:
    """Where the data folder holds a manifest trial's recording, in either layout (None
    without a file or a data folder)."""
    if info.file is None:
        return None
    try:
        return data_layout(data_dir).path(info.file)
    except EtidError:  # no data folder: no file can be the trial's
        return None


def _same_file(a: Path, b: Path | None) -> bool:
    try:
        return b is not None and a.samefile(b)
    except OSError:
        return False


def _manifest_info_for(path: Path, data_dir: str | Path | None) -> TrialInfo | None:
    """The manifest entry whose recording ``path`` is (the very file in the data folder)."""
    for info in read_manifest(manifest_path()).values():
        names = {Path(f).name for f in (info.file, info.upstream) if f}
        if path.name in names and _same_file(path, manifest_file(info, data_dir)):
            return info
    return None


def read_recording(
    path: str | Path,
    *,
    rig: str | Path | None = None,
    trial_id: str | None = None,
    data_dir: str | Path | None = None,
) -> Trial:
    """Read and validate a CSV in the lab's format.

    Args:
        path: the CSV file (``time_sec, press_psi_1, flow_lpm_1, reel_lin_mm_1, ...``).
        rig: a rig description (``.toml``/``.json``, see :func:`load_rig`); by default the
            known parameters of ``experiments/rig.toml`` for manifest trials, none for
            other files.
        trial_id: id to give a user's file (not a manifest id, alias or ``demo``). By
            default the file is the manifest trial whose recording it is (the file in the
            data folder), any other file a user trial ``user-<stem>-<sha256[:8]>``.
        data_dir: the data folder that holds the manifest's recordings (see
            :func:`etid.paths.data_dir`).

    Returns:
        The trial, with tidy SI data (see the module docstring), the file's SHA-256 and the
        warnings about its content.

    Raises:
        EtidError: the file is missing, unreadable, empty, not a CSV, lacks a required column,
            has a non-numeric/NaN/inf value in a used column, non-increasing time, fewer than
            ``MIN_SAMPLES`` samples, values in the wrong units or implausible content, or
            ``trial_id`` names a recorded trial. The one-line message names the file, the
            row (1-based line of the file, header = 1) and column.
    """
    path = Path(path)
    info = _manifest_info_for(path, data_dir)
    if trial_id is not None:
        named = find_trial_id(trial_id)
        if named is not None and (info is None or info.id != named):
            raise _fail(
                path.name or str(path),
                f"trial id {trial_id!r} names the recorded trial {named!r}, and this file is "
                "not its recording in the data folder (expected another id for a user file)",
            )
    return _read(path, info, rig=rig, trial_id=trial_id)


def _read(
    path: Path, info: TrialInfo | None, *, rig: str | Path | None, trial_id: str | None = None
) -> Trial:
    """Read ``path`` as the manifest trial ``info`` (None: a user's file)."""
    fname = path.name or str(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise _fail(
            fname, f"not found at {path} (expected a CSV file in the lab's format)"
        ) from None
    except IsADirectoryError:
        raise _fail(
            fname, f"{path} is a folder (expected a CSV file in the lab's format)"
        ) from None
    except OSError as exc:
        raise os_error(path, "read", exc) from None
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
    _check_content(fname, cols, lines)

    if info is None:
        tid = trial_id or user_trial_id(path, sha256)
        info = _user_info(tid, path, df, cols.get("supply_psi"), sha256)
        known = load_rig(rig) if rig is not None else {}
        named = find_trial_id(path.name) or find_trial_id(path.stem)
        notes = (
            [
                f"named like the recording of trial {named!r} but not that file in the data "
                f"folder: read as the user's trial {tid!r}"
            ]
            if named is not None and trial_id is None
            else []
        )
    else:
        known = load_rig(rig) if rig is not None else manifest_rig()
        notes = []
    warnings = notes + _content_warnings(cols, info.kind)
    for w in warnings:
        log.warning("%s: %s", fname, w)
    t = cols["time_sec"]
    if t[0] < 0 or t[0] > MAX_START_S:
        t = t - t[0]

    nan = np.full(len(df), np.nan)
    data = pd.DataFrame(
        {
            T: t,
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
    return Trial(
        id=info.id,
        data=data,
        info=info,
        path=path,
        sha256=sha256,
        rig=known,
        warnings=tuple(warnings),
    )


def check_recording(
    path: str | Path, rig: str | Path | None = None, data_dir: str | Path | None = None
) -> str:
    """Validate a recording and return its :meth:`Trial.summary` (``etid check FILE.csv``),
    warnings included.

    Raises:
        EtidError: as :func:`read_recording`.
    """
    return read_recording(path, rig=rig, data_dir=data_dir).summary()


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
    return _read(path, info, rig=None)
