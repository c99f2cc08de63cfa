"""Copy the median of several train.py runs (seeds) into agents/pretrained, and table all of them.

    python tools/ship_median.py --to agents/pretrained/residual_dobc_tuned runs/residual_dobc_tuned_s{0,1,2}

The median is by the best checkpoint's selection score on the held-out seeds (`best/meta.json`,
the selection train.py made: the mission IAE, or for a residual on a mixture the worst ratio of a
part's mission IAE to its base's); ties are broken by the seed. The copy leaves out `checkpoints/`,
`tensorboard/` (a run's resumable state, not its result) and `best/COMPLETE` (the marker of the
unit write, `baselines.rundir`) and refuses to replace an existing
directory unless --overwrite is given.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
from pathlib import Path


def best_of(run: Path) -> dict:
    meta = json.loads((run / "best" / "meta.json").read_text())
    record = json.loads((run / "config.json").read_text())
    result = json.loads((run / "result.json").read_text()) if (run / "result.json").exists() else {}
    with (run / "eval.csv").open() as fh:
        first = next(csv.DictReader(fh))  # step 0: the baseline alone, for a residual that starts at zero
    baseline = float(first.get("iae_mission") or first["iae"])
    return {
        "run": str(run),
        "seed": record["args"]["seed"],
        "best_iae": float(meta.get("iae_mission", meta["iae"])),
        "score": float(meta.get("selection_score", meta.get("iae_mission", meta["iae"]))),
        "best_step": int(meta["timesteps"]),
        "baseline_iae": baseline,
        "wall_time_s": result.get("wall_time_s"),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--to", type=Path, required=True)
    p.add_argument("--overwrite", action="store_true")
    args = p.parse_args(argv)
    rows = sorted((best_of(r) for r in args.runs), key=lambda r: (r["score"], r["seed"]))
    median = rows[(len(rows) - 1) // 2]
    print("| seed | selection score | best held-out mission IAE | baseline | change | at agent step | wall [s] |")
    print("|---|---|---|---|---|---|---|")
    for r in sorted(rows, key=lambda r: r["seed"]):
        mark = " (shipped: median)" if r is median else ""
        print(f"| {r['seed']}{mark} | {r['score']:.4f} | {r['best_iae']:.4f} | {r['baseline_iae']:.4f} | "
              f"{100 * (r['best_iae'] / r['baseline_iae'] - 1):+.1f}% | {r['best_step']:,d} | {r['wall_time_s']} |")  # fmt: skip
    if args.to.exists():
        if not args.overwrite:
            raise SystemExit(f"{args.to} exists; pass --overwrite to replace it")
        shutil.rmtree(args.to)
    shutil.copytree(
        median["run"], args.to, ignore=shutil.ignore_patterns("checkpoints", "tensorboard", ".lock", "COMPLETE")
    )
    (args.to / "seeds.json").write_text(json.dumps({"median_of": rows, "shipped": median}, indent=2) + "\n")
    print(f"copied {median['run']} -> {args.to}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
