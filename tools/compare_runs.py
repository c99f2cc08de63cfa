"""Learning curves of several train.py runs in one figure, and their table.

    python tools/compare_runs.py --out docs/training/ablations.png runs/abl/* runs/residual_dobc_tuned_s0

Each run's `eval.csv` (the deterministic policy's mean IAE on the held-out seeds, the stochastic
policy's training return) against control steps (agent steps x its action repeat, read from
`config.json`), relative to the baseline's IAE on the same seeds (the step-0 row of a residual
that starts at zero). Prints a Markdown table: best IAE and where, last IAE, wall time.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
from pathlib import Path


def read_run(run: Path) -> dict:
    record = json.loads((run / "config.json").read_text())
    repeat = int(record.get("residual", {}).get("action_repeat", 1))
    with (run / "eval.csv").open() as fh:
        rows = [{k: float(v) if v not in ("", None) else None for k, v in r.items()} for r in csv.DictReader(fh)]
    return {"name": run.name, "record": record, "repeat": repeat, "rows": rows}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--out", type=Path, default=None, help="PNG of the curves")
    p.add_argument("--title", default="held-out IAE relative to the baseline's")
    args = p.parse_args(argv)
    runs = [read_run(r) for r in args.runs if (r / "eval.csv").is_file()]
    print("| run | base | residual | k | best IAE (ratio to base) at control steps | last IAE | wall [s] |")
    print("|---|---|---|---|---|---|---|")
    for run in runs:
        rows, a = run["rows"], run["record"]["args"]
        base_iae = rows[0]["iae"]
        best = min(rows, key=lambda r: r["iae_mission"] if r.get("iae_mission") is not None else r["iae"])
        print(
            f"| {run['name']} | {a['base']} | {a.get('residual', 'torque')} | {run['repeat']} | {best['iae']:.4f} "
            f"({best['iae'] / base_iae:.3f}) at {int(best['timesteps'] * run['repeat']):,d} | "
            f"{rows[-1]['iae']:.4f} ({rows[-1]['iae'] / base_iae:.3f}) | {rows[-1]['wall_time_s']:.0f} |"
        )
    if args.out is not None:
        os.environ.setdefault("MPLBACKEND", "Agg")
        import matplotlib.pyplot as plt

        fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
        for run in runs:
            rows = run["rows"]
            x = [r["timesteps"] * run["repeat"] / 1e6 for r in rows]
            ax.plot(x, [r["iae"] / rows[0]["iae"] for r in rows], marker="o", ms=3, label=run["name"])
            pts = [(xi, r["train_return"]) for xi, r in zip(x, rows, strict=True) if r.get("train_return") is not None]
            if pts:
                ax2.plot(*zip(*pts, strict=True), marker=".", label=run["name"])
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_xlabel("control steps [millions]")
        ax.set_ylabel("mean IAE / baseline's (deterministic, held-out seeds)")
        ax.set_title(args.title)
        ax2.set_xlabel("control steps [millions]")
        ax2.set_ylabel("stochastic policy's mean episode return (training)")
        ax2.set_title("training return")
        ax.legend(fontsize=7)
        fig.tight_layout()
        args.out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.out, dpi=110)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
