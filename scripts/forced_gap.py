"""How far each saved fit's best forced stage ended below its optimum's J.

Run from the repository root::

    python scripts/forced_gap.py            # the lab fits in fits/
    python scripts/forced_gap.py F.json ... # any saved fits

A forced stage imposes the data's own switching times on the model (no thresholds); a gap
of a few units of J says the thresholds found do not reproduce the switching that fits best
(a threshold basin the search missed, or the threshold law's mismatch with the data).
:func:`etid.fitting.optimum.forced_gap`; the verdict names gaps above
``FORCED_GAP_NAMED``. The recovery benchmark's rows carry the same figure (``forced_gap``).
"""

from __future__ import annotations

import sys
from pathlib import Path

from etid.fitting import optimum
from etid.fitting.result import FitResult
from etid.report.tables import load_fits

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str]) -> int:
    fits = [FitResult.load(Path(a)) for a in argv] or load_fits(ROOT / "fits")
    rows = []
    for res in fits:
        opt = res.solver.optimum
        gap = None if opt is None else optimum.forced_gap(opt)
        rows.append((res.trial_id, opt.J if opt else float("nan"), gap))
    rows.sort(key=lambda r: -(r[2] if r[2] is not None else -1e9))
    print(f"{'trial':<16} {'J':>9} {'forced gap':>10}")
    for trial, J, gap in rows:
        g = "—" if gap is None else f"{gap:.2f}"
        print(f"{trial:<16} {J:9.2f} {g:>10}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
