"""Default against tuned gains (and the oracle bound) on the benchmark's scenarios.

    python -m baselines.compare --episodes 32 --out baselines/tuned/comparison.json

Every base flies the same episodes per scenario (seeds `BENCH_SEED_BASE + i`, the benchmark's),
with zero residual, in one native vector env per (scenario, base). Prints a Markdown table (mean
IAE, failures, mean max swing, mean return) and writes the numbers as JSON. "dobc-oracle" is DOBC
fed the true disturbance: a bound, not a realizable controller.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from baselines.cli import quiet_interrupt
from uav_payload_env.scenarios import BENCH_SEED_BASE, SCENARIOS

from .policy import BaselinePolicy
from .tune import EpisodeSet

__all__ = ["BASES_COMPARED", "compare", "main"]

BASES_COMPARED = ("reference", "reference-tuned", "dobc", "dobc-tuned", "dobc-oracle")


def compare(scenarios, bases, episodes: int, seed_base: int = BENCH_SEED_BASE) -> dict:
    """{scenario: {base: metrics}} with the metrics of `EpisodeSet.run` (means over the episodes)."""
    results: dict = {}
    for name in scenarios:
        scenario = SCENARIOS[name]
        results[name] = {}
        for base in bases:
            episode_set = EpisodeSet(episodes, seed_base, scenario.env_id, env_kwargs=scenario.kwargs)
            metrics = episode_set.run(BaselinePolicy(base, episode_set.env))
            metrics.pop("episode_returns")
            results[name][base] = metrics
    return results


def table(results: dict) -> str:
    lines = [
        "| scenario | base | IAE [m s] | vs untuned | failures | max swing [deg] | return |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, by_base in results.items():
        for base, m in by_base.items():
            family = "dobc" if base.startswith("dobc") else "reference"
            ref = by_base.get(family, {}).get("iae")
            change = f"{100 * (m['iae'] - ref) / ref:+.0f}%" if ref and base != family else ""
            lines.append(
                f"| {name} | {base} | {m['iae']:.3f} | {change} | {m['failures']}/{m['episodes']} | "
                f"{m['max_swing_deg']:.2f} | {m['return']:.1f} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from baselines.cli import DefaultsHelpFormatter
    from uav_payload_env.io import atomic_write_text

    from .policy import BASES

    p = argparse.ArgumentParser(prog="python -m baselines.compare", description=__doc__.splitlines()[0],
                                formatter_class=DefaultsHelpFormatter)  # fmt: skip
    p.add_argument("--episodes", type=int, default=32, help="episodes per scenario and base (the same seeds for all)")
    p.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=list(SCENARIOS),
                   help="benchmark scenarios (uav_payload_env.scenarios)")  # fmt: skip
    p.add_argument("--bases", nargs="+", default=list(BASES_COMPARED), choices=list(BASES),
                   help="baselines to fly (baselines.policy.BASES)")  # fmt: skip
    p.add_argument("--out", type=Path, default=None, help="JSON file for the numbers (default: none written)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.out is not None:  # checked before the comparison, not at the write
        if not args.out.name or args.out.is_dir():
            p.error(f"--out {args.out} is a directory; --out names the JSON file to write")
        for parent in args.out.parents:
            if parent.exists() and not parent.is_dir():
                p.error(f"--out {args.out}: {parent} is not a directory")
        if args.out.exists() and not args.overwrite:
            p.error(f"{args.out} exists; pass --overwrite to replace it")
    started = time.time()
    results = compare(args.scenarios, args.bases, args.episodes)
    print(table(results))
    print(f"\n{args.episodes} episodes per scenario, seeds {BENCH_SEED_BASE} + i; {time.time() - started:.0f} s")
    if args.out is not None:
        record = {
            "command": "python -m baselines.compare " + " ".join(sys.argv[1:] if argv is None else argv),
            "seeds": f"{BENCH_SEED_BASE} + i, i < {args.episodes}",
            "results": results,
        }
        atomic_write_text(args.out, json.dumps(record, indent=2) + "\n")
    return 0


main = quiet_interrupt(main, "nothing was written (the JSON file is written at the end)")

if __name__ == "__main__":
    sys.exit(main())
