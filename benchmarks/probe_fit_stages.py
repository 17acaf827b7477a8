"""Where one fit's time goes: the wall time of each stage of ``etid fit`` in one process.

    python benchmarks/probe_fit_stages.py tube1_t4

runs ``etid fit --trial <trial> --jobs 1 --force -q`` into a temporary folder with the
stages' functions wrapped by a timer and prints, for each, its calls and total wall time
[s] (inclusive: a stage that calls another counts its time too; the forced starts' continued
runs, ``forced_refine``, include those a run continues itself), then the fit's own total. One
process, so the stages add up to the fit; with ``--jobs 2`` the independent ones overlap.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

from etid import cli
from etid.fitting import events, optimum, shooting

STAGES: tuple[tuple[Any, str, str], ...] = (
    (shooting.ShootingNLP, "__init__", "multiple shooting: build the NLPs"),
    (shooting.ShootingNLP, "solve", "multiple shooting: IPOPT"),
    (events, "forced_screen", "forced screen (short runs at 1 ms)"),
    (events, "forced_refine", "continued forced starts"),
    (optimum, "_free_screen", "free-running screen"),
    (optimum, "one_run", "runs (forced and free-running)"),
    (optimum, "own_switching_refine", "runs refined by their own switching"),
    (optimum, "unseen_search", "thresholds and Lmax searches (runs and last)"),
    (optimum, "local_search", "local searches (runs and last)"),
)


def _timed(f: Callable[..., Any], label: str, wall: Counter, calls: Counter) -> Callable[..., Any]:
    def timed(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return f(*args, **kwargs)
        finally:
            wall[label] += time.perf_counter() - t0
            calls[label] += 1

    return timed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trial", help="a trial id, e.g. tube1_t4")
    args = ap.parse_args(argv)
    wall: Counter = Counter()
    calls: Counter = Counter()
    for owner, name, label in STAGES:
        setattr(owner, name, _timed(getattr(owner, name), label, wall, calls))
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):  # the fit's summary: not needed here
            rc = cli.main(
                ["fit", "--trial", args.trial, "--jobs", "1", "--force", "-q", "--out-dir", out]
            )
        total = time.perf_counter() - t0
    if rc != 0:
        return rc
    print(f"etid fit --trial {args.trial} --jobs 1: {total:.1f} s (start-up, fit, figure)")
    for _, _, label in STAGES:
        if calls[label]:
            print(f"  {label}: {wall[label]:.1f} s ({calls[label]} calls)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
