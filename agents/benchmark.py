"""Score the baselines and the learned residuals on the same episodes (IAE, ISE, ITAE, ...).

    python benchmark.py --out results/benchmark          # from a checkout
    python -m agents.benchmark --out results/benchmark   # from an installed package (or uav-benchmark)

Policies: Reference and DOBC with the hand-chosen gains, Reference-tuned and DOBC-tuned with the
gains of `baselines/tuned/` (`python -m baselines.tune`), DOBC-oracle (the tuned DOBC fed the true
disturbance: an upper bound, not realizable), the residual policies over the tuned baselines and PPO from scratch (the
shipped models under agents/pretrained, or --residual-dobc-tuned / --residual-reference-tuned /
--scratch run directories), and optionally residuals over the hand-chosen baselines
(--residual-dobc / --residual-reference). Scenarios: `uav_payload_env.scenarios.SCENARIOS`. Every policy flies the
same episodes (seeds BENCH_SEED_BASE + i: the same winds, payloads and initial states).

Results are kept per (scenario, policy) block in --out/blocks/, each with the fingerprint of every
input that changes it (scenario and environment definition, seeds, episode length, the policy's
base, residual settings, model, statistics and gains files, the package's source code and the
library versions). A rerun reuses the blocks whose fingerprint matches, computes the missing
ones, and keeps the blocks of other scenarios or policies; a block whose inputs changed is
recomputed only with --overwrite. From the blocks of this configuration it writes episodes.csv
(one row per episode), summary.csv, summary.md (mean +- 95% CI, failure rate with its Wilson
interval, rank, change against Reference, DOBC and DOBC-tuned), metrics_<scenario>.png,
trajectory_<scenario>.png and run.json.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import platform
import re
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from agents.rundir import (
    DefaultsHelpFormatter,
    invoked_as,
    output_directory,
    quiet_interrupt,
    read_json_file,
    thread_count,
)

PRETRAINED = Path(__file__).resolve().parent / "pretrained"
BASELINE_POLICIES = (("Reference", "reference"), ("Reference-tuned", "reference-tuned"), ("DOBC", "dobc"),
                     ("DOBC-tuned", "dobc-tuned"), ("DOBC-oracle", "dobc-oracle"))  # fmt: skip
NOT_REALIZABLE = {"DOBC-oracle"}
# The base each learned policy's option takes (its run record's `base`; None: no base).
SLOT_BASES = {"Residual-DOBC-tuned": "dobc-tuned", "Residual-Reference-tuned": "reference-tuned",
              "Residual-DOBC": "dobc", "Residual-Reference": "reference", "PPO-scratch": None}  # fmt: skip
# The files benchmark.py writes at the top of --out (and metrics_/trajectory_<scenario>.png).
OUTPUT_FILES = ("episodes.csv", "summary.csv", "summary.md", "run.json")
EPISODE_FIELDS = ("scenario", "policy", "episode", "seed", "iae", "iae_mission", "ise", "itae", "rmse",
                  "max_swing_deg", "control_effort", "failed", "return", "max_error", "episode_time",
                  "termination_code")  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    from uav_payload_env.scenarios import SCENARIOS

    p = argparse.ArgumentParser(
        prog=invoked_as("benchmark.py", "agents.benchmark", "uav-benchmark"),
        description="Benchmark the baselines and learned residual policies on the same episodes.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("--out", type=output_directory, required=True, help="output directory")
    p.add_argument("--episodes", type=int, default=20, help="episodes per scenario (same seeds for every policy)")
    p.add_argument(
        "--scenarios", default="all", help="comma-separated scenario names, or 'all': " + ", ".join(SCENARIOS)
    )
    p.add_argument("--baselines", default="all",
                   help="comma-separated baseline labels, or 'all': " + ", ".join(n for n, _ in BASELINE_POLICIES))  # fmt: skip
    p.add_argument("--residual-dobc-tuned", type=Path, default=PRETRAINED / "residual_dobc_tuned",
                   help="run dir of the residual over DOBC-tuned ('' to skip)")  # fmt: skip
    p.add_argument("--residual-reference-tuned", type=Path, default=PRETRAINED / "residual_reference_tuned",
                   help="run dir of the residual over Reference-tuned ('' to skip)")  # fmt: skip
    p.add_argument("--scratch", type=Path, default=PRETRAINED / "ppo_scratch",
                   help="run dir of a PPO policy trained from scratch (--base none; '' to skip)")  # fmt: skip
    p.add_argument("--residual-dobc", type=Path, default=None,
                   help="run dir of a residual over the hand-chosen DOBC (the second session's: "
                        "agents/pretrained/residual_dobc)")  # fmt: skip
    p.add_argument(
        "--residual-reference",
        type=Path,
        default=None,
        help="run dir of a residual over the hand-chosen Reference (agents/pretrained/residual_reference)",
    )
    p.add_argument(
        "--max-episode-steps",
        type=int,
        default=None,
        help="end episodes after this many control steps, or at the end of the mission if that comes first (tests; default: the mission's end)",
    )
    p.add_argument("--overwrite", action="store_true", help="recompute blocks whose inputs changed")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--threads", type=thread_count, default="adaptive",
                   help="numba threads of the vector envs ('adaptive': measured, 'auto': one thread below 65,536 "
                        "envs, or a count); results do not depend on it")  # fmt: skip
    return p


def policies_from_args(args) -> list:
    from agents.policies import baseline_policy, load_trained_policy

    wanted = [n for n, _ in BASELINE_POLICIES] if args.baselines == "all" else args.baselines.split(",")
    known = dict(BASELINE_POLICIES)
    unknown = [n for n in wanted if n not in known]
    if unknown:
        raise ValueError(f"unknown baselines {unknown}; available: {', '.join(known)}")
    specs = [baseline_policy(name, known[name]) for name in known if name in wanted]
    learned = (("Residual-DOBC-tuned", args.residual_dobc_tuned), ("Residual-Reference-tuned",
               args.residual_reference_tuned), ("Residual-DOBC", args.residual_dobc),
               ("Residual-Reference", args.residual_reference), ("PPO-scratch", args.scratch))  # fmt: skip
    for name, path in learned:
        if path is not None and str(path) not in ("", "."):
            spec = load_trained_policy(path, name=name)
            if spec.base != SLOT_BASES[name]:  # the row's name says what the policy is
                option = "--" + ("scratch" if name == "PPO-scratch" else name.lower())
                raise ValueError(f"{option} {path}: that run's base is {spec.base or 'none'}, not "
                                 f"{SLOT_BASES[name] or 'none'}; give it to the option of its base")  # fmt: skip
            specs.append(spec)
    return specs


def policy_digest(spec) -> str | None:
    """The digest of every file a policy's actions depend on: the bytes it was loaded from
    (`PolicySpec.digest`: run record, model, statistics) and the tuned-gains file of its base."""
    from agents.evaluation import file_digest

    parts = [spec.digest] if spec.digest else []
    if spec.base and spec.base.endswith(("-tuned", "-oracle")):
        from baselines.gains import tuned_gains_path

        parts.append(file_digest([tuned_gains_path("reference" if spec.base.startswith("reference") else "dobc")]))
    return ":".join(parts) or None


# Modules that format, train or tune but do not change what an episode of a given policy gives.
_NOT_IN_EPISODES = {
    "benchmark.py",
    "report.py",
    "train.py",
    "training.py",
    "tune.py",
    "bench.py",
    "bench_rk5.py",
    "bench_training.py",
    "thread_rates.py",
}


def code_digest() -> str:
    """SHA-256 of the source of the packages that compute a result."""
    import agents
    import baselines
    import uav_payload_env
    from agents.evaluation import file_digest

    sources = []
    for package in (uav_payload_env, baselines, agents):
        sources += sorted(Path(package.__file__).parent.rglob("*.py"))
    return file_digest([p for p in sources if p.name not in _NOT_IN_EPISODES])


def block_components(scenario: str, spec, seeds: list[int], max_steps, code: str) -> dict:
    import gymnasium as gym
    import numba
    import stable_baselines3
    import torch

    from uav_payload_env.scenarios import SCENARIOS

    scene = SCENARIOS[scenario]
    registered = gym.spec(scene.env_id)
    return {
        "scenario": scene.to_dict(),
        "registered": {"kwargs": registered.kwargs, "max_episode_steps": registered.max_episode_steps},
        "seeds": [int(s) for s in seeds],
        "max_episode_steps": max_steps,
        "policy": {
            "name": spec.name,
            "base": spec.base,
            "residual": spec.residual,
            "files": policy_digest(spec),
        },
        "code": code,
        "libraries": {
            "numpy": np.__version__,
            "numba": numba.__version__,
            "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__,
            "gymnasium": gym.__version__,
        },
    }


def block_path(out: Path, scenario: str, policy: str) -> Path:
    return out / "blocks" / scenario / f"{policy}.json"


# The fields every episode record of a block holds (EPISODE_FIELDS less those the table adds).
_RECORD_FIELDS = tuple(f for f in EPISODE_FIELDS if f not in ("scenario", "policy", "episode"))
_CORRUPT = {"fingerprint": "corrupt", "components": {}, "episodes": []}


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def read_block(path: Path) -> dict | None:
    """A stored block, None if there is none, or a block that matches nothing (recomputed with
    --overwrite) if the file is not one: unreadable, not a block's JSON, or an episode record
    without every metric as a number."""
    if not os.path.lexists(path):
        return None
    if path.is_symlink() or not path.is_file():
        raise ValueError(f"{path} is not a regular file; remove it (a block is recomputed in its place)")
    try:
        block = read_json_file(path, 64 * 2**20, "benchmark block")
    except ValueError:
        return dict(_CORRUPT)
    valid = (
        isinstance(block, dict)
        and isinstance(block.get("fingerprint"), str)
        and isinstance(block.get("components"), dict)
        and isinstance(block.get("episodes"), list)
        and all(isinstance(r, dict) and all(_is_number(r.get(f)) for f in _RECORD_FIELDS) for r in block["episodes"])
    )
    return block if valid else dict(_CORRUPT)


def changed_inputs(old: dict, new: dict) -> list[str]:
    return [k for k in new if old.get(k) != new[k]] or ["unknown"]


def fmt_seconds(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 60} min {seconds % 60:02d} s" if seconds >= 60 else f"{seconds} s"


def write_outputs(out: Path, rows: list[dict], table: list[dict]) -> None:
    from agents.report import write_summary
    from uav_payload_env.io import atomic_write_text

    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=EPISODE_FIELDS, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(out / "episodes.csv", buffer.getvalue())
    write_summary(out, table, NOT_REALIZABLE)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    from uav_payload_env.scenarios import BENCH_SEED_BASE, SCENARIOS

    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.max_episode_steps is not None and args.max_episode_steps < 2:
        parser.error(f"--max-episode-steps must be >= 2, got {args.max_episode_steps}")
    scenarios = list(SCENARIOS) if args.scenarios == "all" else [s.strip() for s in args.scenarios.split(",")]
    unknown = [s for s in scenarios if s not in SCENARIOS]
    if unknown:
        parser.error(f"unknown scenarios {unknown}; available: {', '.join(SCENARIOS)}")
    out: Path = args.out
    if out.exists() and not out.is_dir():
        parser.error(f"--out {out} exists and is not a directory")
    from agents.rundir import RunLock, RunLockedError, clean_temporary_files, import_held

    # Every block needs them (the policies, the versions in its components): a Ctrl-C while they
    # load waits for them, instead of cutting `import torch` short (which can abort the process).
    import_held("numba", "torch", "torch._dynamo", "stable_baselines3")
    from agents.model_io import ModelLoadError
    from agents.normalization import NormalizationError

    try:
        specs = policies_from_args(args)
    except (ModelLoadError, NormalizationError, ValueError) as exc:
        parser.error(str(exc))
    bad = [s.name for s in specs if not re.fullmatch(r"[A-Za-z0-9_.+-]+", s.name)]
    if bad:
        parser.error(f"policy names must be letters, digits and _.+- only: {bad}")
    try:  # before any episode: an unwritable or busy --out is refused at once
        lock = RunLock(out, "benchmark output")
    except (RunLockedError, OSError) as exc:
        parser.error(f"--out {out}: {exc}")
    try:
        if (out / "episodes.csv").exists() and not (out / "blocks").is_dir() and not args.overwrite:
            parser.error(f"{out} holds benchmark results in an older format (no blocks/); pass --overwrite "
                         "to replace them or choose another --out")  # fmt: skip
        if not (out / "blocks").is_dir() and not args.overwrite:  # not a benchmark output: the files are the user's
            plots = [f"{kind}_{name}.png" for name in SCENARIOS for kind in ("metrics", "trajectory")]
            held = [n for n in (*OUTPUT_FILES, *plots) if (out / n).exists()]
            if held:
                parser.error(f"{out} is not a benchmark output directory (no blocks/) but holds {', '.join(held)}, "
                             "which the benchmark would replace; pass --overwrite to replace them or choose "
                             "another --out")  # fmt: skip
        try:
            (out / "blocks").mkdir(exist_ok=True)
        except OSError as exc:
            parser.error(f"--out {out}: cannot create {out / 'blocks'} ({exc})")
        clean_temporary_files(out, recursive=True)
        return run(args, argv, out, scenarios, specs, BENCH_SEED_BASE, parser)
    finally:
        lock.release()


def run(args, argv, out: Path, scenarios, specs, seed_base: int, parser) -> int:
    from agents.evaluation import run_block, stable_hash, summarize
    from agents.model_io import ModelLoadError
    from agents.report import plot_metrics, plot_trajectories
    from uav_payload_env import __version__
    from uav_payload_env.io import atomic_write_text
    from uav_payload_env.scenarios import SCENARIOS

    seeds = [seed_base + i for i in range(args.episodes)]
    code = code_digest()
    plan, conflicts, valid = [], [], []
    for scenario in SCENARIOS:
        for spec in specs:
            components = block_components(scenario, spec, seeds, args.max_episode_steps, code)
            key = stable_hash(components)
            try:
                stored = read_block(block_path(out, scenario, spec.name))
            except ValueError as exc:
                parser.error(str(exc))
            matching = stored if stored is not None and stored["fingerprint"] == key else None
            if scenario in scenarios:
                if stored is not None and matching is None and not args.overwrite:
                    changed = ", ".join(changed_inputs(stored["components"], components))
                    conflicts.append(f"{scenario}/{spec.name} ({changed})")
                plan.append((scenario, spec, components, key, matching))
            elif matching is not None:
                valid.append((scenario, spec, key, matching))  # an earlier run's block of this configuration
    if conflicts:
        parser.error(f"{out} holds results computed with other inputs for {len(conflicts)} blocks: "
                     f"{'; '.join(conflicts[:4])}{' ...' if len(conflicts) > 4 else ''}. Pass --overwrite to "
                     "recompute them, or choose another --out")  # fmt: skip
    start = time.time()
    traces: dict[str, dict] = {s: {} for s in scenarios}
    computed, elapsed = 0, 0.0
    to_compute = sum(1 for *_, stored in plan if stored is None)
    rows: list[dict] = []
    for index, (scenario, spec, components, key, stored) in enumerate(plan, start=1):
        label = f"[{index:>2}/{len(plan)}] {scenario} / {spec.name}"
        block_start = time.time()
        try:
            if stored is not None:
                records = stored["episodes"]
                trace = (
                    run_block(scenario, spec, seeds[:1], args.max_episode_steps, True, args.threads)[1]
                    if not args.no_plots
                    else None
                )
                print(f"{label}: reused ({len(records)} episodes)", flush=True)
            else:
                records, trace = run_block(
                    scenario, spec, seeds, args.max_episode_steps, not args.no_plots, args.threads
                )
                block = {"scenario": scenario, "policy": spec.name, "fingerprint": key, "components": components,
                         "episodes": records, "wall_time_s": round(time.time() - block_start, 2)}  # fmt: skip
                atomic_write_text(block_path(out, scenario, spec.name), json.dumps(block, indent=1) + "\n")
                computed += 1
                elapsed += time.time() - block_start
                eta = elapsed / computed * (to_compute - computed)
                print(f"{label}: {len(records)} episodes in {time.time() - block_start:.1f} s "
                      f"(time left ~{fmt_seconds(eta)})", flush=True)  # fmt: skip
        except ModelLoadError as exc:
            parser.error(str(exc))
        rows += [{"scenario": scenario, "policy": spec.name, "episode": i, **rec} for i, rec in enumerate(records)]
        if trace is not None:
            traces[scenario][spec.name] = trace
    for scenario, spec, _key, block in valid:
        rows += [
            {"scenario": scenario, "policy": spec.name, "episode": i, **r} for i, r in enumerate(block["episodes"])
        ]
    current = {(s, spec.name) for s, spec, *_ in plan} | {(s, spec.name) for s, spec, *_ in valid}
    kept = sorted(str(p.relative_to(out / "blocks")) for p in (out / "blocks").rglob("*.json")
                  if (p.parent.name, p.stem) not in current)  # fmt: skip
    table = summarize(rows)
    write_outputs(out, rows, table)
    if not args.no_plots:
        for scenario in scenarios:
            plot_metrics(out, table, scenario)
            if traces[scenario]:
                plot_trajectories(out, scenario, traces[scenario])
    record = {
        "command": shlex.join(["python", "benchmark.py", *argv]),
        "seeds": seeds,
        "scenarios": {s: SCENARIOS[s].to_dict() for s in scenarios},
        "policies": [{"name": s.name, "base": s.base, "residual": s.residual, "source": s.source} for s in specs],
        "blocks": {f"{s}/{spec.name}": key for s, spec, _, key, _ in plan},
        "blocks_from_earlier_runs": {f"{s}/{spec.name}": key for s, spec, key, _ in valid},
        "kept_blocks_not_in_this_summary": kept,
        "computed_blocks": computed,
        "wall_time_s": round(time.time() - start, 1),
        "versions": {"uav_payload_env": __version__, "python": platform.python_version(), "numpy": np.__version__},
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "load_average_at_end": os.getloadavg(),
    }
    atomic_write_text(out / "run.json", json.dumps(record, indent=2) + "\n")
    print((out / "summary.md").read_text())
    if kept:
        print(f"kept {len(kept)} blocks of other inputs in {out}/blocks, not in this summary: {', '.join(kept[:6])}")
    print(f"wrote {out} in {record['wall_time_s']} s ({computed} blocks computed, {len(plan) - computed} reused)")
    return 0


main = quiet_interrupt(main, "the blocks finished so far are kept in --out's blocks/ and the same command reuses them")

if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    raise SystemExit(main())
