"""Regenerate the golden trajectories (``evtmod-reference/``) with the author's own simulator.

The golden files are the reference simulator of B. Hannaford's evtMod repository (forward
Euler, ``simulation.simulate`` of evtMod at commit 0466091, 27 Aug 2024) run on each of his 30
hand-tuned sets (evtParams at commit a30ec16: ``2Comp/`` and ``1Comp/``, sets 0-8 and 10-15)
from 0 to 8 s, each at the step ``dt`` of its own parameter file. This script does that again
from checkouts of the two repositories and writes, into ``--out``:

* ``<group>_set<N>.csv``: every ``n``-th step, ``n = 2.5 ms / dt`` (3200 rows, one every 2.5 ms
  of simulated time), the 19 quantities ``simulate`` returns, in its order, as ``%.10g``;
* ``<group>_set<N>.params.json``: the parameter dictionary the run used (the set's file as the
  author's ``loadParams`` reads it, plus the ``COMP1`` default ``simulate`` adds);
* ``index.json``: per set, the data file's hash, ``dt``, ``every_nth_step`` and ``rows``.

Each set runs in a fresh process, as the author ran one set per invocation: the simulator keeps
the tube volume in module state (``et_lib.Vet.LP``) that is initialised only once per import.
The author's code needs numpy and matplotlib (``et_lib`` imports pyplot; the Agg backend is
used). Nothing of the author's code is copied into etid; it is imported from the checkout.

Usage (from etid's repository root, in its venv)::

    git clone https://github.com/blake5634/evtMod && git -C evtMod checkout 0466091
    git clone https://github.com/blake5634/evtParams evtMod/evtParams
    git -C evtMod/evtParams checkout a30ec16   # not evtMod's submodule commit a1a867a
    python scripts/regenerate_golden.py --evtmod evtMod --out golden \\
        --compare ../shared/data/evtmod-reference
    ETID_REFERENCE_DIR=golden python -m pytest tests/integration/test_golden.py

``--compare DIR`` reports, per set, the largest difference from an existing golden folder; the
committed golden files were reproduced this way with no difference in any printed digit.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

EVTMOD_COMMIT = "0466091319221ba1a7d805c27c781007d560681c"
EVTPARAMS_COMMIT = "a30ec1650c34c1495b47cae709a5b96fed343444"
GROUPS = {"2comp": "2Comp", "1comp": "1Comp"}
SETS = (*range(9), *range(10, 16))
T_END_S = 8.0
RECORD_EVERY_S = 2.5e-3
COLUMNS = (
    "t",
    "theta",
    "theta_dot",
    "state",
    "L",
    "Lc",
    "L_dot",
    "f_source",
    "f_T",
    "P_C1",
    "P_C2",
    "P_breakaway",
    "P_stuck",
    "V_C1",
    "V_et",
    "F_ever",
    "F_coulomb",
    "F_drag",
    "F_net",
)
"""The golden CSV's columns: the tuple ``simulation.simulate`` returns, in its order."""


def head_commit(checkout: Path) -> str | None:
    out = subprocess.run(
        ["git", "-C", str(checkout), "rev-parse", "HEAD"],
        capture_output=True,
        text=True,
        check=False,
    )
    return out.stdout.strip() if out.returncode == 0 else None


def run_set(evtmod: str, evtparams: str, group: str, number: int, out: str) -> dict:
    """One set through the author's simulator, in this (fresh) process; returns its index entry."""
    os.environ.setdefault("MPLBACKEND", "Agg")
    sys.path.insert(0, evtmod)
    import et_lib  # the author's library, from the checkout
    import numpy as np
    import simulation

    folder = os.path.join(evtparams, GROUPS[group])
    uc = et_lib.loadUnitConv(evtparams, "unitConv.txt")
    pd = et_lib.loadParams(folder, f"Set{number}Params.txt")
    results = simulation.simulate(pd, uc, 0.0, T_END_S)  # adds the COMP1 default to pd
    dt = float(pd["dt"])
    every = round(RECORD_EVERY_S / dt)
    table = np.column_stack([np.asarray(r, dtype=float) for r in results])[::every]
    name = f"{group}_set{number}"
    lines = [",".join(COLUMNS)]
    for row in table:
        cells = [f"{v:.10g}" for v in row]
        cells[COLUMNS.index("state")] = str(int(row[COLUMNS.index("state")]))
        lines.append(",".join(cells))
    Path(out, f"{name}.csv").write_text("\n".join(lines) + "\n")
    Path(out, f"{name}.params.json").write_text(json.dumps(pd, indent=1, sort_keys=True))
    return {
        "data_file_hash": str(pd.get("DataFile")),
        "dt": dt,
        "every_nth_step": every,
        "rows": len(table),
    }


def compare(new: Path, old: Path, name: str) -> str:
    """The largest absolute difference per column, and whether every printed digit agrees."""
    import numpy as np

    a = np.genfromtxt(new / f"{name}.csv", delimiter=",", names=True)
    b = np.genfromtxt(old / f"{name}.csv", delimiter=",", names=True)
    if a.shape != b.shape:
        return f"{name}: {a.shape[0]} rows, the old file has {b.shape[0]}"
    worst = {c: float(np.max(np.abs(a[c] - b[c]))) for c in COLUMNS}
    same = (new / f"{name}.csv").read_text() == (old / f"{name}.csv").read_text()
    diffs = ", ".join(f"{c} {v:.3g}" for c, v in worst.items() if v > 0) or "none"
    return f"{name}: {'identical' if same else 'differs'} (largest differences: {diffs})"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--evtmod", type=Path, required=True, help="checkout of evtMod at 0466091")
    p.add_argument(
        "--evtparams",
        type=Path,
        help="checkout of evtParams at a30ec16 (default: EVTMOD/evtParams)",
    )
    p.add_argument("--out", type=Path, required=True, help="folder for the golden files")
    p.add_argument("--compare", type=Path, help="an existing golden folder to compare with")
    p.add_argument("--jobs", type=int, default=2, help="parallel processes")
    p.add_argument(
        "--allow-other-commits", action="store_true", help="run even if a checkout is elsewhere"
    )
    args = p.parse_args(argv)
    evtmod = args.evtmod.resolve()
    evtparams = (args.evtparams or args.evtmod / "evtParams").resolve()
    for path, want in ((evtmod, EVTMOD_COMMIT), (evtparams, EVTPARAMS_COMMIT)):
        if not (path / ("simulation.py" if want == EVTMOD_COMMIT else "2Comp")).exists():
            p.error(
                f"{path}: not a checkout of {'evtMod' if want == EVTMOD_COMMIT else 'evtParams'}"
            )
        have = head_commit(path)
        if have != want and not args.allow_other_commits:
            p.error(f"{path} is at {have or 'an unknown commit'}, expected {want[:7]}")
    args.out.mkdir(parents=True, exist_ok=True)
    jobs = [(g, n) for g in GROUPS for n in SETS]
    index = {}
    with ProcessPoolExecutor(max_workers=args.jobs, max_tasks_per_child=1) as pool:
        futures = {
            f"{g}_set{n}": pool.submit(run_set, str(evtmod), str(evtparams), g, n, str(args.out))
            for g, n in jobs
        }
        for name, fut in futures.items():
            index[name] = fut.result()
            print(f"{name}: dt {index[name]['dt']:g} s, {index[name]['rows']} rows", flush=True)
    (args.out / "index.json").write_text(json.dumps(index, indent=1, sort_keys=True))
    print(f"wrote {len(index)} golden trajectories to {args.out}")
    if args.compare:
        for name in sorted(index):
            print(compare(args.out, args.compare, name))
    return 0


if __name__ == "__main__":
    sys.exit(main())
