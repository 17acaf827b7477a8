"""How the multiple-shooting starts and continuation stages of saved fits ended.

Run from the repository root, after the recovery benchmark::

    python scripts/shooting_status.py benchmarks/out/recovery/fits_v10

Counts, over every saved fit under the folders given (default: ``fits/``), IPOPT's status of
each start and of each continuation stage (sharper smoothing than the starts'), and how many
stopped at iteration 0 with ``Invalid_Number_Detected`` (a NaN at the first evaluation).
"""

from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

from etid.errors import EtidError
from etid.report.tables import load_fits

ROOT = Path(__file__).resolve().parents[1]


def _status(status: str, iterations: int) -> str:
    return f"{status} in {'0' if iterations == 0 else '>0'} it"


def main(argv: list[str]) -> int:
    folders = [Path(a) for a in argv] or [ROOT / "fits"]
    starts: Counter[str] = Counter()
    stages: Counter[str] = Counter()
    n_fits = 0
    for folder in folders:
        for d in sorted({p.parent for p in folder.rglob("*.json")}):
            try:
                fits = load_fits(d)  # a folder of fits of one kind; other results passed over
            except EtidError:
                continue  # no fits here (e.g. a folder of analyses)
            for res in fits:
                solver = res.solver
                n_fits += 1
                first = max((s.smoothing for s in solver.stages), default=None)
                for s in solver.starts:
                    starts[_status(s.status, s.iterations)] += 1
                for s in solver.stages:
                    if s.smoothing != first:
                        stages[_status(s.status, s.iterations)] += 1
    print(f"{n_fits} fits")
    for name, counts in (("starts", starts), ("continuation stages", stages)):
        total = sum(counts.values())
        print(f"{name}: {total}")
        for status, n in counts.most_common():
            print(f"  {n:4d}  {status}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
