"""Write ``experiments/upstream.toml``: the upstream files etid reads, with their checksums.

Maintainer tool, run once per change of the pinned commits. For every file of a data folder in
etid's layout (``../shared/data/evtmod``) it finds the file's upstream path
(:func:`etid.data.layout.upstream_path`), checks that the upstream file at the pinned commit
is identical (its git blob sha1 in ``upstream-layout.txt``, the listing of the upstream
repositories at those commits, or in a clone given with ``--evtmod-git``/``--evtparams-git``)
and records its size, sha256 and git blob sha1. ``etid data fetch`` downloads exactly these
files and refuses any whose sha256 differs.

    python scripts/make_upstream_registry.py --data ../shared/data/evtmod \\
        --listing ../shared/data/upstream-layout.txt [--evtmod-git CLONE] [--out FILE]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from etid._io import atomic_write_text
from etid.data.layout import EVTPARAMS, upstream_path
from etid.data.upstream import git_blob_sha1, sha256_of

EVTMOD = ("evtMod", "blake5634/evtMod")
EVTPARAMS_REPO = (EVTPARAMS, "blake5634/evtParams")


def read_listing(path: Path) -> tuple[dict[str, str], dict[str, str]]:
    """(commits by repository name, git blob sha1 by tree path) of ``upstream-layout.txt``."""
    commits: dict[str, str] = {}
    blobs: dict[str, str] = {}
    section = None
    for line in path.read_text().splitlines():
        if line.startswith("# github.com/blake5634/") and " at commit " in line:
            name = line.split("github.com/blake5634/")[1].split()[0]
            commits[name] = line.split(" at commit ")[1].split()[0]
        elif line.startswith("## "):
            section = line[3:].strip()
        elif line and not line.startswith("#") and section:
            rel, _size, sha1 = line.split("\t")
            blobs[rel if section == EVTMOD[0] else f"{EVTPARAMS}/{rel}"] = sha1
    return commits, blobs


def blob_in_clone(git_dir: Path | None, commit: str, path: str) -> str | None:
    if git_dir is None:
        return None
    out = subprocess.run(
        ["git", "-C", str(git_dir), "rev-parse", f"{commit}:{path}"],
        capture_output=True,
        text=True,
        check=False,
    )
    return out.stdout.strip() if out.returncode == 0 else None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, required=True, help="data folder in etid's layout")
    p.add_argument("--listing", type=Path, required=True, help="upstream-layout.txt")
    p.add_argument("--evtmod-git", type=Path, help="a clone of evtMod (for unlisted files)")
    p.add_argument("--evtparams-git", type=Path, help="a clone of evtParams")
    p.add_argument("--out", type=Path, default=Path("experiments/upstream.toml"))
    args = p.parse_args(argv)
    commits, blobs = read_listing(args.listing)
    clones = {EVTMOD[0]: args.evtmod_git, EVTPARAMS: args.evtparams_git}
    entries, problems = [], []
    for f in sorted(q for q in args.data.rglob("*") if q.is_file()):
        rel = f.relative_to(args.data).as_posix()
        tree = upstream_path(rel)
        if tree.startswith(EVTPARAMS + "/"):
            repo, path = EVTPARAMS, tree.removeprefix(EVTPARAMS + "/")
        else:
            repo, path = EVTMOD[0], tree
        mine = git_blob_sha1(f)
        theirs = blobs.get(tree) or blob_in_clone(clones[repo], commits[repo], path)
        if theirs is None:
            problems.append(f"{rel}: {tree} is not in the listing (pass a clone to check it)")
            continue
        if theirs != mine:
            problems.append(f"{rel}: differs from {repo} {tree} (blob {mine} vs {theirs})")
            continue
        entries.append((repo, path, f.stat().st_size, sha256_of(f), mine))
    for line in problems:
        print(line, file=sys.stderr)
    lines = [
        "# The lab's public files etid reads, at the commits its results were made with.",
        "# Written by scripts/make_upstream_registry.py from ../shared/data/evtmod and",
        "# ../shared/data/upstream-layout.txt (each file identical upstream by git blob sha1).",
        "# `etid data fetch` downloads them (raw.githubusercontent.com/<slug>/<commit>/<path>)",
        "# into a tree laid out as a clone of evtMod with evtParams in its submodule folder, and",
        "# refuses a file whose sha256 differs.",
        "# path: in the repository; bytes, sha256: the file; git_sha1: `git hash-object`",
        "",
    ]
    for (name, slug), folder in ((EVTMOD, ""), (EVTPARAMS_REPO, EVTPARAMS)):
        lines += [
            f"[repositories.{name}]",
            f'slug = "{slug}"',
            f'commit = "{commits[name]}"',
            f'folder = "{folder}"',
            "",
        ]
    for repo, path, size, sha256, sha1 in entries:
        lines += [
            "[[files]]",
            f'repo = "{repo}"',
            f'path = "{path}"',
            f"bytes = {size}",
            f'sha256 = "{sha256}"',
            f'git_sha1 = "{sha1}"',
            "",
        ]
    atomic_write_text(args.out, "\n".join(lines))
    print(f"wrote {args.out}: {len(entries)} files, {sum(e[2] for e in entries)} bytes")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
