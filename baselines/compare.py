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
    p = argparse.ArgumentParser(prog="python -m baselines.compare", description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=32)
    p.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=list(SCENARIOS))
    p.add_argument("--bases", nargs="+", default=list(BASES_COMPARED))
    p.add_argument("--out", type=Path, default=None, help="JSON file for the numbers")
    args = p.parse_args(argv)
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
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(record, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
