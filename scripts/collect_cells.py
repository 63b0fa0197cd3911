#!/usr/bin/env python3
"""Brings finished evaluation cells from a run's folder into the committed results.

    scripts/collect_cells.py SRC DST [--only METHOD/DOMAIN ...] [--withdraw METHOD/DOMAIN ...]
        [--auc target/release/auc]

SRC is an `auc eval ... --out SRC` folder (typically a clean worktree's `results/table-5-1`),
DST the committed one. Every finished cell under SRC/cells that DST lacks or holds differently
is copied with its timing file (SRC's configuration must be DST's, but for [learner] where
no AUC cell is collected) — with `--only`, only those of the method/domains named (a
worktree also holds cells of older code that DST has replaced); `--withdraw` first removes DST's cells and timings of a
method/domain (cells of older code being replaced). SRC's provenance entries that DST lacks are
added (one replaces a DST entry only where that is an earlier snapshot of the same run: same
command and commit, no further along, and gone from SRC). Then `auc eval merge` rewrites
the tables, plots, report and timing.json from DST's cells. Maintainers' tooling: the project
itself needs no Python.
"""

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

# What only AUC's rows read (coordinator::evaluation::AUC_ONLY): cells of the other rows made
# under another [learner] are the same cells.
AUC_ONLY = {"learner"}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("src", type=Path)
    ap.add_argument("dst", type=Path)
    ap.add_argument("--withdraw", action="append", default=[])
    ap.add_argument("--only", action="append", default=[])
    ap.add_argument("--auc", default="target/release/auc")
    a = ap.parse_args()

    for md in a.withdraw:
        for sub in ("cells", "timing"):
            d = a.dst / sub / md
            if d.exists():
                print(f"withdrawn: {d}")
                shutil.rmtree(d)

    ours_config = tomllib.loads((a.dst / "config.toml").read_text())
    theirs_config = tomllib.loads((a.src / "config.toml").read_text())
    changed = {k for k in ours_config.keys() | theirs_config.keys()
               if ours_config.get(k) != theirs_config.get(k)}
    if changed - AUC_ONLY:
        sys.exit(f"{a.src} was made with another configuration ({sorted(changed)} differ)")
    copied = 0
    for cell in sorted((a.src / "cells").rglob("*.json")):
        rel = cell.relative_to(a.src / "cells")
        if a.only and str(rel.parent) not in a.only:
            continue
        if changed and rel.parts[0].startswith("auc"):
            sys.exit(f"{rel}: an AUC cell made with another [learner] than {a.dst}'s")
        dst = a.dst / "cells" / rel
        if dst.exists() and dst.read_bytes() == cell.read_bytes():
            continue
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(cell, dst)
        timing = a.src / "timing" / rel
        if timing.exists():
            (a.dst / "timing" / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(timing, a.dst / "timing" / rel)
        else:
            print(f"warning: no timing for {rel}", file=sys.stderr)
        print(f"cell: {rel}")
        copied += 1

    ours = json.loads((a.dst / "provenance.json").read_text())
    theirs = json.loads((a.src / "provenance.json").read_text())
    for entry in theirs:
        if entry in ours:
            continue
        # An earlier snapshot of this same run (a running evaluation rewrites its entry as it
        # goes): same command and commit, no further along, and no longer in SRC. Two runs of
        # one command at one commit are two entries, both kept.
        stale = [
            i
            for i, e in enumerate(ours)
            if e.get("command") == entry.get("command")
            and e.get("commit") == entry.get("commit")
            and e not in theirs
            and e.get("cells_run", 0) <= entry.get("cells_run", 0)
            and e.get("wall_s", 0.0) <= entry.get("wall_s", 0.0)
        ]
        if stale:
            ours[stale[0]] = entry
        else:
            ours.append(entry)
        print(f"provenance: {entry.get('command')} @ {entry.get('commit', '')[:7]}")
    (a.dst / "provenance.json").write_text(json.dumps(ours, indent=2, ensure_ascii=False) + "\n")

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "merged"
        subprocess.run([a.auc, "eval", "merge", str(a.dst), "--out", str(out)], check=True)
        for f in out.iterdir():
            if f.is_file() and f.name != "lock":
                shutil.copyfile(f, a.dst / f.name)
        shutil.rmtree(a.dst / "plots", ignore_errors=True)
        shutil.copytree(out / "plots", a.dst / "plots")
    print(f"{copied} cells collected")
    return 0


if __name__ == "__main__":
    sys.exit(main())
