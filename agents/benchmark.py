"""Score the baselines and the learned residuals on the same episodes (IAE, ISE, ITAE, ...).

    python benchmark.py --out results/benchmark          # from a checkout
    python -m agents.benchmark --out results/benchmark   # from an installed package (or uav-benchmark)

Policies: Reference and DOBC with the hand-chosen gains, Reference-tuned and DOBC-tuned with the
gains of `baselines/tuned/` (`python -m baselines.tune`), DOBC-oracle (the tuned DOBC fed the true
disturbance: an upper bound, not realizable), the residual policies over the tuned baselines and
PPO from scratch (the shipped models under agents/pretrained, or --residual-dobc-tuned /
--residual-reference-tuned / --scratch run directories in their place), and any train.py run
beside them (`--policy NAME=RUN_DIR`, a row NAME). Scenarios: `uav_payload_env.scenarios.SCENARIOS`.
Every policy flies the same episodes (seeds BENCH_SEED_BASE + i: the same winds, payloads and
initial states).

Results are kept per (scenario, policy) block in --out/blocks/, each with the fingerprint of every
input that changes it (scenario and environment definition, seeds, episode length, the policy's
base, residual settings, model, statistics and gains files, the package's source code and the
library versions). A rerun reuses the blocks whose fingerprint matches, computes the missing
ones, and keeps the blocks of other scenarios or policies; a block whose inputs changed is
recomputed only with --overwrite. From the blocks of this configuration it writes episodes.csv
(one row per episode), summary.csv, summary.md (mean +- 95% CI, failure rate with its Wilson
interval, rank, change against Reference, DOBC and DOBC-tuned), metrics_<scenario>.png,
trajectory_<scenario>.png and run.json, and prints a compact table (mean IAE and failure rate per
scenario and policy; `--summary` prints it again from --out without computing anything).

The baselines' blocks (the controllers: deterministic functions of the scenario, the seeds and the
gains) are also kept in a cache shared by every --out (`--cache-dir`, by default
$XDG_CACHE_HOME/uav-payload-env/benchmark or ~/.cache/uav-payload-env/benchmark; `--no-cache`):
a block is taken from it only when its fingerprint and the machine's CPU (whose instruction sets
numpy's and numba's arithmetic depends on) are those of this run.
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

from baselines.cli import (
    DefaultsHelpFormatter,
    NotedInterrupt,
    invoked_as,
    output_directory,
    quiet_interrupt,
    thread_count,
)
from baselines.rundir import EXIT_OUTPUT_ERROR, OutputError, check_writable, output_file, read_json_file

PRETRAINED = Path(__file__).resolve().parent / "pretrained"
BASELINE_POLICIES = (("Reference", "reference"), ("Reference-tuned", "reference-tuned"), ("DOBC", "dobc"),
                     ("DOBC-tuned", "dobc-tuned"), ("DOBC-oracle", "dobc-oracle"))  # fmt: skip
NOT_REALIZABLE = {"DOBC-oracle"}
# The base each learned policy's option takes (its run record's `base`; None: no base).
SLOT_BASES = {"Residual-DOBC-tuned": "dobc-tuned", "Residual-Reference-tuned": "reference-tuned", "PPO-scratch": None}
# The files benchmark.py writes at the top of --out (and metrics_/trajectory_<scenario>.png).
OUTPUT_FILES = ("episodes.csv", "summary.csv", "summary.md", "run.json")
EPISODE_FIELDS = ("scenario", "policy", "episode", "seed", "iae", "iae_mission", "ise", "itae", "rmse",
                  "max_swing_deg", "control_effort", "failed", "return", "max_error", "episode_time",
                  "termination_code")  # fmt: skip
SHIPPED_ROWS = (*(n for n, _ in BASELINE_POLICIES), *SLOT_BASES)
POLICY_NAME = re.compile(r"[A-Za-z0-9_.+-]+")  # a block's file name and a CSV cell


def run_directory(text: str) -> Path | None:
    """argparse type of a run-directory option: '' (the row is skipped) or a directory holding a
    run record, checked at once (before the imports of the learning libraries)."""
    if not text.strip():
        return None
    path = Path(text)
    if not path.exists():
        raise argparse.ArgumentTypeError(f"{text} does not exist")
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is not a directory (a train.py run directory is)")
    if not (path / "config.json").exists():
        raise argparse.ArgumentTypeError(f"{text} has no config.json (not a train.py run directory)")
    return path


def named_run(text: str) -> tuple[str, Path]:
    """argparse type of --policy: NAME=RUN_DIR."""
    name, sep, directory = text.partition("=")
    if not sep or not name or not directory:
        raise argparse.ArgumentTypeError(f"must be NAME=RUN_DIR, got {text!r}")
    if not POLICY_NAME.fullmatch(name):
        raise argparse.ArgumentTypeError(f"{text!r}: the name must be letters, digits and _.+- only")
    path = run_directory(directory)
    if path is None:
        raise argparse.ArgumentTypeError(f"must be NAME=RUN_DIR, got {text!r}")
    return name, path


def default_cache_dir() -> Path:
    """$XDG_CACHE_HOME/uav-payload-env/benchmark, or ~/.cache/uav-payload-env/benchmark."""
    base = os.environ.get("XDG_CACHE_HOME") or ""
    root = Path(base) if os.path.isabs(base) else Path.home() / ".cache"  # the XDG spec ignores a relative path
    return root / "uav-payload-env" / "benchmark"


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
    p.add_argument("--residual-dobc-tuned", type=run_directory, default=PRETRAINED / "residual_dobc_tuned",
                   help="run dir of the residual over DOBC-tuned, in the shipped one's row ('' to skip)")  # fmt: skip
    p.add_argument("--residual-reference-tuned", type=run_directory, default=PRETRAINED / "residual_reference_tuned",
                   help="run dir of the residual over Reference-tuned, in the shipped one's row ('' to skip)")  # fmt: skip
    p.add_argument("--scratch", type=run_directory, default=PRETRAINED / "ppo_scratch",
                   help="run dir of a PPO policy trained from scratch (--base none; '' to skip)")  # fmt: skip
    p.add_argument("--policy", type=named_run, action="append", default=None, metavar="NAME=RUN_DIR",
                   help="a train.py run directory of any base (read from its run record), in a row NAME beside the "
                        "shipped ones (repeatable)")  # fmt: skip
    p.add_argument(
        "--max-episode-steps",
        type=int,
        default=None,
        help="end episodes after this many control steps, or at the end of the mission if that comes first (tests; default: the mission's end)",
    )
    p.add_argument("--overwrite", action="store_true", help="recompute blocks whose inputs changed")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--cache-dir", type=output_directory, default=None,
                   help="cache of the baselines' blocks shared by every --out (default: "
                        "$XDG_CACHE_HOME/uav-payload-env/benchmark, or ~/.cache/uav-payload-env/benchmark)")  # fmt: skip
    p.add_argument("--no-cache", action="store_true", help="neither read nor write the cache of baseline blocks")
    p.add_argument("--summary", action="store_true",
                   help="print the compact table of --out's summary.csv and the paths of its tables and figures, "
                        "computing nothing (a full run ends with the same print)")  # fmt: skip
    p.add_argument("--threads", type=thread_count, default="adaptive",
                   help="numba threads of the vector envs ('adaptive': measured, 'auto': one thread below 65,536 "
                        "envs, or a count); results do not depend on it")  # fmt: skip
    return p


def _learned_slots(args) -> list[tuple[str, Path]]:
    slots = (("Residual-DOBC-tuned", args.residual_dobc_tuned),
             ("Residual-Reference-tuned", args.residual_reference_tuned), ("PPO-scratch", args.scratch))  # fmt: skip
    return [(name, path) for name, path in slots if path is not None]


def check_rows(args) -> None:
    """Refuse unknown --baselines and a --policy NAME that is another row's (or a shipped row's)
    label, before anything is loaded."""
    wanted = [n for n, _ in BASELINE_POLICIES] if args.baselines == "all" else args.baselines.split(",")
    known = dict(BASELINE_POLICIES)
    unknown = [n for n in wanted if n not in known]
    if unknown:
        raise ValueError(f"unknown baselines {unknown}; available: {', '.join(known)}")
    seen: dict[str, str] = {}
    for name, path in args.policy:
        value = f"--policy {name}={path}"
        if name in SHIPPED_ROWS:
            raise ValueError(f"{value}: {name} is the label of a shipped row; give the policy another name")
        if name in seen:
            raise ValueError(f"{value}: the name {name} is already the row of {seen[name]}")
        seen[name] = value


def policies_from_args(args) -> list:
    from agents.policies import baseline_policy, load_trained_policy

    check_rows(args)
    known = dict(BASELINE_POLICIES)
    wanted = list(known) if args.baselines == "all" else args.baselines.split(",")
    specs = [baseline_policy(name, known[name]) for name in known if name in wanted]
    for name, path in _learned_slots(args):
        spec = load_trained_policy(path, name=name)
        if spec.base != SLOT_BASES[name]:  # the row's name says what the policy is
            option = "--" + ("scratch" if name == "PPO-scratch" else name.lower())
            raise ValueError(f"{option} {path}: that run's base is {spec.base or 'none'}, not "
                             f"{SLOT_BASES[name] or 'none'}; give it to the option of its base")  # fmt: skip
        specs.append(spec)
    for name, path in args.policy:  # any base: the run record says which
        specs.append(load_trained_policy(path, name=name))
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


def _is_block(block) -> bool:
    """Whether a JSON value is a block: fingerprint, components and episode records with every
    metric as a number."""
    return (
        isinstance(block, dict)
        and isinstance(block.get("fingerprint"), str)
        and isinstance(block.get("components"), dict)
        and isinstance(block.get("episodes"), list)
        and all(isinstance(r, dict) and all(_is_number(r.get(f)) for f in _RECORD_FIELDS) for r in block["episodes"])
    )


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
    return block if _is_block(block) else dict(_CORRUPT)


def host_identity() -> dict:
    """What a block's last digits depend on besides its fingerprint: the CPU, whose instruction sets
    numpy's dispatched kernels and numba's machine code use (the same inputs give other last digits
    on an AVX-512 host), and numpy's switches for them."""
    import llvmlite.binding as llvm

    try:
        from numpy._core._multiarray_umath import __cpu_features__
    except ImportError:  # numpy < 2
        from numpy.core._multiarray_umath import __cpu_features__
    try:
        features = llvm.get_host_cpu_features().flatten()
    except RuntimeError:  # llvmlite cannot read them on this platform
        features = ""
    return {
        "machine": platform.machine(),
        "cpu": llvm.get_host_cpu_name(),
        "cpu_features": features,
        "numpy_cpu_features": sorted(k for k, v in __cpu_features__.items() if v),
        "numpy_environment": {k: v for k, v in os.environ.items() if k.startswith("NPY_") and "CPU" in k},
    }


class BlockCache:
    """The baselines' blocks shared by every --out: DIR/<hash>.json, one per (fingerprint, host).

    A block is taken from it only if the file holds this host's identity and a block whose
    fingerprint is the one asked for and is the hash of its own components, with one episode per
    seed of this run, in order; anything else is passed over (and replaced when this run computes
    the block). Files are written atomically. A cache that cannot be written is reported once and
    then left alone: it never stops a run.
    """

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self.host = host_identity()
        self.broken: str | None = None

    def path(self, key: str) -> Path:
        from agents.evaluation import stable_hash

        return self.directory / f"{stable_hash({'fingerprint': key, 'host': self.host})}.json"

    def get(self, key: str, seeds: list[int]) -> dict | None:
        from agents.evaluation import stable_hash

        path = self.path(key)
        try:
            if path.is_symlink() or not path.is_file():
                return None
            entry = read_json_file(path, 64 * 2**20, "cached benchmark block")
        except (OSError, ValueError):  # unreadable, or not JSON: not a block of this run
            return None
        if not isinstance(entry, dict) or entry.get("host") != self.host:
            return None
        block = entry.get("block")
        if not _is_block(block) or block["fingerprint"] != key or stable_hash(block["components"]) != key:
            return None
        if [r["seed"] for r in block["episodes"]] != [int(s) for s in seeds]:
            return None
        return block

    def put(self, key: str, block: dict) -> None:
        from uav_payload_env.io import atomic_write_text

        if self.broken is not None:
            return
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            atomic_write_text(self.path(key), json.dumps({"host": self.host, "block": block}, indent=1) + "\n")
        except OSError as exc:
            self.broken = str(exc)
            print(f"note: cannot write the block cache {self.directory} ({exc}); the run goes on without it",
                  flush=True)  # fmt: skip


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


def print_results(out: Path, table: list[dict]) -> None:
    """The compact table (`agents.report.compact_table`), then where the full tables and figures are."""
    from agents.report import compact_table
    from uav_payload_env.scenarios import SCENARIOS

    print("\n".join(compact_table(table, NOT_REALIZABLE)))
    print(f"\nfull tables: {out / 'summary.md'}, {out / 'summary.csv'}, {out / 'episodes.csv'}")
    figures = [out / f"{kind}_{s}.png" for s in SCENARIOS for kind in ("metrics", "trajectory")]
    figures = [f for f in figures if f.is_file()]
    if 0 < len(figures) <= 4:
        print(f"figures: {', '.join(str(f) for f in figures)}")
    elif figures:
        print(f"figures: {out}/metrics_<scenario>.png and {out}/trajectory_<scenario>.png ({len(figures)} files)")


def print_summary(out: Path) -> None:
    """The compact table of --out's summary.csv (what --summary prints, and a run at its end).

    Raises:
        ValueError: there is no summary.csv, or it is not the benchmark's.
    """
    path = out / "summary.csv"
    if not path.is_file():
        raise ValueError(f"{path} does not exist; run the benchmark with this --out first")
    with path.open(newline="") as fh:
        table = list(csv.DictReader(fh))
    if not table or not {"scenario", "policy", "iae_mean", "failed_mean"} <= set(table[0]):
        raise ValueError(f"{path} is not a benchmark summary (no scenario, policy, iae_mean and failed_mean)")
    print_results(out, table)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    args.policy = args.policy or []
    from uav_payload_env.scenarios import BENCH_SEED_BASE, SCENARIOS

    out: Path = args.out
    if args.summary:
        try:
            print_summary(out)
        except ValueError as exc:
            parser.error(f"--summary: {exc}")
        return 0
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.max_episode_steps is not None and args.max_episode_steps < 2:
        parser.error(f"--max-episode-steps must be >= 2, got {args.max_episode_steps}")
    scenarios = list(SCENARIOS) if args.scenarios == "all" else [s.strip() for s in args.scenarios.split(",")]
    unknown = [s for s in scenarios if s not in SCENARIOS]
    if unknown:
        parser.error(f"unknown scenarios {unknown}; available: {', '.join(SCENARIOS)}")
    if args.no_cache and args.cache_dir is not None:
        parser.error("--cache-dir and --no-cache exclude each other")
    try:
        check_rows(args)
    except ValueError as exc:
        parser.error(str(exc))
    if out.exists() and not out.is_dir():
        parser.error(f"--out {out} exists and is not a directory")
    try:  # before torch loads and any block is computed
        check_writable(out, ("blocks", *(f"blocks/{s}" for s in scenarios)))
    except OutputError as exc:
        return _refused(exc)
    from baselines.cli import import_held
    from baselines.rundir import RunLock, RunLockedError, clean_temporary_files

    # Every block needs them (the policies, the versions in its components): a Ctrl-C while they
    # load waits for them, instead of cutting `import torch` short (which can abort the process).
    import_held("numba", "torch", "torch._dynamo", "stable_baselines3")
    from agents.model_io import ModelLoadError
    from agents.normalization import NormalizationError

    try:
        specs = policies_from_args(args)
    except (ModelLoadError, NormalizationError, ValueError) as exc:
        parser.error(str(exc))
    bad = [s.name for s in specs if not POLICY_NAME.fullmatch(s.name)]
    if bad:
        parser.error(f"policy names must be letters, digits and _.+- only: {bad}")
    try:  # before any episode: an unwritable or busy --out is refused at once
        with output_file(out / ".lock"):
            lock = RunLock(out, "benchmark output")
    except RunLockedError as exc:
        parser.error(f"--out {out}: {exc}")
    except OutputError as exc:  # a full disk has no room for the lock's pid
        return _refused(exc)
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
        cache = None if args.no_cache else BlockCache(args.cache_dir or default_cache_dir())
        return run(args, argv, out, scenarios, specs, BENCH_SEED_BASE, parser, cache)
    finally:
        lock.release()


def _refused(exc: OutputError) -> int:
    """The line and exit status of an --out that cannot be written, found before any block."""
    print(f"{exc}; nothing was computed: {exc.remedy} or choose another --out, then run the command again",
          file=sys.stderr, flush=True)  # fmt: skip
    return EXIT_OUTPUT_ERROR


def _kept_note(out: Path, written: list[str]) -> str:
    """What an interrupted run leaves: the blocks it wrote to --out, which the same command reuses."""
    if not written:
        return f"no block had finished: none was written to {out / 'blocks'}"
    return f"{_finished(out, written)}; the same command reuses them"


def _finished(out: Path, written: list[str]) -> str:
    names = ", ".join(written[:3]) + (", ..." if len(written) > 3 else "")
    count = f"{len(written)} block{'s' if len(written) > 1 else ''}"
    return f"{count} finished and kept in {out / 'blocks'} ({names})"


def _output_error_line(out: Path, exc: OutputError, written: list[str], tabled: list[int]) -> str:
    """The line of a write that failed: the file and the reason, the blocks kept (each file is old
    or new: the writes are atomic) and what the same command does afterwards."""
    if tabled:  # the blocks were all kept; a table or figure could not be written
        count = f"{tabled[0]} block{'s' if tabled[0] != 1 else ''}"
        return (f"{exc}; the {count} of this configuration are kept in {out / 'blocks'} and the tables written "
                f"before are whole (each file old or new): {exc.remedy}, then the same command reuses the "
                "blocks and writes the tables")  # fmt: skip
    if not written:
        return f"{exc}; no block was written to {out / 'blocks'}: {exc.remedy}, then run the same command again"
    return f"{exc}; {_finished(out, written)}: {exc.remedy}, then the same command reuses them and computes the rest"


def run(args, argv, out: Path, scenarios, specs, seed_base: int, parser, cache: BlockCache | None = None) -> int:
    """The benchmark in the locked `out`: plan the blocks, compute or reuse them, write the outputs.
    A Ctrl-C ends in a `NotedInterrupt` that says which blocks were kept; a write that fails (a
    full disk) in one line saying the same, and exit status EXIT_OUTPUT_ERROR."""
    written: list[str] = []  # the blocks this run wrote to --out
    tabled: list[int] = []  # once the tables are written: the number of blocks they hold
    try:
        return _run(args, argv, out, scenarios, specs, seed_base, parser, cache, written, tabled)
    except KeyboardInterrupt:
        raise NotedInterrupt(_kept_note(out, written)) from None
    except OutputError as exc:
        print(_output_error_line(out, exc, written, tabled), file=sys.stderr, flush=True)
        return EXIT_OUTPUT_ERROR


def _run(args, argv, out: Path, scenarios, specs, seed_base: int, parser, cache, written: list[str],
         tabled: list[int]) -> int:  # fmt: skip
    from agents.evaluation import run_block, stable_hash, summarize
    from agents.model_io import ModelLoadError
    from agents.report import plot_metrics, plot_trajectories, policy_colors
    from baselines.cli import CompileWatch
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
                cached = None
                if matching is None and cache is not None and spec.act is None:  # a baseline: the controller
                    cached = cache.get(key, seeds)
                plan.append((scenario, spec, components, key, matching, cached))
            elif matching is not None:
                valid.append((scenario, spec, key, matching))  # an earlier run's block of this configuration
    if conflicts:
        parser.error(f"{out} holds results computed with other inputs for {len(conflicts)} blocks: "
                     f"{'; '.join(conflicts[:4])}{' ...' if len(conflicts) > 4 else ''}. Pass --overwrite to "
                     "recompute them, or choose another --out")  # fmt: skip
    start = time.time()
    traces: dict[str, dict] = {s: {} for s in scenarios}
    computed, from_cache, working = 0, 0, 0.0  # working: seconds of computed blocks, less numba's compilation
    to_compute = sum(1 for *_, stored, cached in plan if stored is None and cached is None)
    rows: list[dict] = []
    with CompileWatch() as compiling:
        for index, (scenario, spec, components, key, stored, cached) in enumerate(plan, start=1):
            label = f"[{index:>2}/{len(plan)}] {scenario} / {spec.name}"
            block_start, compiled_before = time.time(), compiling.seconds
            try:
                trace = None
                if stored is not None or cached is not None:
                    records = (stored or cached)["episodes"]
                    if not args.no_plots:
                        trace = run_block(scenario, spec, seeds[:1], args.max_episode_steps, True, args.threads)[1]
                    if stored is not None:
                        print(f"{label}: reused ({len(records)} episodes)", flush=True)
                    else:
                        path = block_path(out, scenario, spec.name)
                        with output_file(path):
                            atomic_write_text(path, json.dumps(cached, indent=1) + "\n")
                        written.append(f"{scenario}/{spec.name}")
                        from_cache += 1
                        print(f"{label}: from the cache ({len(records)} episodes, {cache.directory})", flush=True)
                else:
                    records, trace = run_block(
                        scenario, spec, seeds, args.max_episode_steps, not args.no_plots, args.threads
                    )
                    block = {"scenario": scenario, "policy": spec.name, "fingerprint": key, "components": components,
                             "episodes": records, "wall_time_s": round(time.time() - block_start, 2)}  # fmt: skip
                    path = block_path(out, scenario, spec.name)
                    with output_file(path):
                        atomic_write_text(path, json.dumps(block, indent=1) + "\n")
                    written.append(f"{scenario}/{spec.name}")
                    if cache is not None and spec.act is None:
                        cache.put(key, block)
                    computed += 1
                    seconds = time.time() - block_start
                    compiled = compiling.seconds - compiled_before
                    working += max(seconds - compiled, 0.0)
                    eta = working / computed * (to_compute - computed)
                    note = f", {compiled:.0f} s of it compiling" if compiled >= 1 else ""
                    print(f"{label}: {len(records)} episodes in {seconds:.1f} s{note} "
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
    tabled.append(len(current))
    with output_file(out / "episodes.csv"):
        write_outputs(out, rows, table)
    if not args.no_plots:
        colors = policy_colors(e["policy"] for e in table)  # one colour per policy in every figure
        for scenario in scenarios:
            with output_file(out / f"metrics_{scenario}.png"):
                plot_metrics(out, table, scenario, colors)
            if traces[scenario]:
                with output_file(out / f"trajectory_{scenario}.png"):
                    plot_trajectories(out, scenario, traces[scenario], colors)
    record = {
        "command": shlex.join(["python", "benchmark.py", *argv]),
        "seeds": seeds,
        "scenarios": {s: SCENARIOS[s].to_dict() for s in scenarios},
        "policies": [{"name": s.name, "base": s.base, "residual": s.residual, "source": s.source} for s in specs],
        "blocks": {f"{s}/{spec.name}": key for s, spec, _, key, *_ in plan},
        "blocks_from_earlier_runs": {f"{s}/{spec.name}": key for s, spec, key, _ in valid},
        "kept_blocks_not_in_this_summary": kept,
        "computed_blocks": computed,
        "blocks_from_cache": from_cache,
        "cache": str(cache.directory) if cache is not None else None,
        "numba_compile_s": round(compiling.seconds, 1),
        "wall_time_s": round(time.time() - start, 1),
        "versions": {"uav_payload_env": __version__, "python": platform.python_version(), "numpy": np.__version__},
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "load_average_at_end": os.getloadavg(),
    }
    with output_file(out / "run.json"):
        atomic_write_text(out / "run.json", json.dumps(record, indent=2) + "\n")
    print()
    print_summary(out)  # from summary.csv, as --summary prints it
    if kept:
        print(f"kept {len(kept)} blocks of other inputs in {out}/blocks, not in this summary: {', '.join(kept[:6])}")
    reused = len(plan) - computed - from_cache
    print(f"wrote {out} in {record['wall_time_s']} s ({computed} blocks computed, {reused} reused"
          + (f", {from_cache} from the cache" if from_cache else "") + ")")  # fmt: skip
    return 0


main = quiet_interrupt(main, "no block was computed: none was kept")

if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    raise SystemExit(main())
