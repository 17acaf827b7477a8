"""The data layer: the trial manifest, recordings in the lab's CSV format, rigs and bursts.

Nothing here simulates: a :class:`Trial` is what was recorded (tidy SI samples) plus what is
known about it. The built-in synthetic ``demo`` trial lives a layer up (:mod:`etid.trials`).
"""

from etid.data.bursts import Bursts, find_bursts, growing_fraction, threshold_estimates
from etid.data.manifest import (
    TrialInfo,
    find_trial_id,
    load_manifest,
    manifest_path,
    resolve_trial_id,
    trials_table,
)
from etid.data.recording import (
    MAX_ABS_PSI,
    MAX_SECONDS,
    MIN_SAMPLES,
    OPTIONAL_COLUMNS,
    REQUIRED_COLUMNS,
    USER_FLOW_GAIN_PRIOR,
    USER_FLOW_LOGGING,
    check_recording,
    load_recorded_trial,
    read_recording,
)
from etid.data.rig import brake_torque_prior, load_rig, manifest_rig, rig_path
from etid.data.trial import Trial, data_sha256

__all__ = [
    "MAX_ABS_PSI",
    "MAX_SECONDS",
    "MIN_SAMPLES",
    "OPTIONAL_COLUMNS",
    "REQUIRED_COLUMNS",
    "USER_FLOW_GAIN_PRIOR",
    "USER_FLOW_LOGGING",
    "Bursts",
    "Trial",
    "TrialInfo",
    "brake_torque_prior",
    "check_recording",
    "data_sha256",
    "find_bursts",
    "find_trial_id",
    "growing_fraction",
    "load_manifest",
    "load_recorded_trial",
    "load_rig",
    "manifest_path",
    "manifest_rig",
    "read_recording",
    "resolve_trial_id",
    "rig_path",
    "threshold_estimates",
    "trials_table",
]
