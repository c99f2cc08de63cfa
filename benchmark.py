"""Score the baselines and the learned residuals on the same episodes (IAE, ISE, ITAE, ...).

    python benchmark.py --out results/benchmark

Policies: Reference, DOBC, residual-over-DOBC and residual-over-Reference (the shipped models in
agents/pretrained, or --residual-dobc / --residual-reference run directories), and PPO from
scratch if --scratch is given. Scenarios: see SCENARIOS below. Every policy flies the same
episodes (same seeds, so the same winds, payloads and initial states); the seeds start at
BENCH_SEED_BASE, disjoint from the training seeds (< 100,000) and train.py's evaluation seeds
(1,000,000 + i).

Writes into --out: episodes.csv (one row per scenario, policy and episode), summary.csv
(scenario,policy,episodes,iae_mean,iae_ci95,...), summary.md (mean +- 95% CI and the change
against Reference and DOBC, as in the paper's Table 1), metrics_<scenario>.png (bar charts),
trajectory_<scenario>.png (one episode, all policies) and run.json. An interrupted run restarted
with the same arguments reuses the finished (scenario, policy) blocks from episodes.csv; other
arguments, or existing results from another configuration, need --overwrite.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

BENCH_SEED_BASE = 2_000_000
PRETRAINED = Path(__file__).resolve().parent / "agents" / "pretrained"
METRICS = ("iae", "ise", "itae", "rmse", "max_swing_deg", "control_effort", "failed")
EPISODE_FIELDS = (
    "scenario",
    "policy",
    "episode",
    "seed",
    *METRICS,
    "max_error",
    "episode_time",
    "termination_code",
)

# name -> (registered id, env kwargs, description). Durations come from the registered time limits.
SCENARIOS: dict[str, tuple[str, dict, str]] = {
    "paper": ("UAVPayload-v0", {}, "the paper's mission and constant wind (2, 1, 0) m/s"),
    "strong_wind": (
        "UAVPayload-v0",
        {"wind": {"type": "random_constant", "speed_range": [4.0, 6.0]}},
        "paper mission, constant wind of 4-6 m/s from a random direction",
    ),
    "gusts": (
        "UAVPayload-v0",
        {
            "wind": {
                "type": "sum",
                "components": [
                    "paper",
                    {"type": "discrete_gust", "amplitude_range": [2.0, 4.0], "n_gusts": 2},
                ],
            }
        },
        "paper mission and wind plus two 1-cosine gusts of 2-4 m/s",
    ),
    "turbulence": (
        "UAVPayload-v0",
        {"wind": "paper_plus_dryden"},
        "paper mission, paper mean wind plus light Dryden turbulence",
    ),
    "payload_off_nominal": (
        "UAVPayload-v0",
        {
            "randomize": {
                "m_p": [0.6, 0.8],
                "l": [1.0, 1.5],
                "m": None,
                "C_d_v": None,
                "C_d_p": None,
            }
        },
        "paper mission and wind, payload 0.6-0.8 kg (nominal 0.4) on a 1-1.5 m rod (nominal 2)",
    ),
    "figure_eight_turbulence": (
        "UAVPayloadFigureEight-v0",
        {"wind": "paper_plus_dryden"},
        "figure-eight tracking in the paper's wind plus light Dryden turbulence",
    ),
    "training_distribution": (
        "UAVPayloadRandomized-v0",
        {},
        "the residuals' training task: random wind, gusts, turbulence, randomized payload, rod, masses",
    ),
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python benchmark.py",
        description="Benchmark Reference, DOBC and learned residual policies on the same episodes.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument(
        "--episodes",
        type=int,
        default=20,
        help="episodes per scenario (same seeds for every policy)",
    )
    p.add_argument(
        "--scenarios",
        default="all",
        help="comma-separated scenario names, or 'all': " + ", ".join(SCENARIOS),
    )
    p.add_argument(
        "--residual-dobc",
        type=Path,
        default=PRETRAINED / "residual_dobc",
        help="run dir of the residual over DOBC ('' to skip)",
    )
    p.add_argument(
        "--residual-reference",
        type=Path,
        default=PRETRAINED / "residual_reference",
        help="run dir of the residual over Reference ('' to skip)",
    )
    p.add_argument(
        "--scratch",
        type=Path,
        default=None,
        help="run dir of a PPO policy trained from scratch (optional)",
    )
    p.add_argument("--max-episode-steps", type=int, default=None, help="shorten episodes (tests)")
    p.add_argument("--overwrite", action="store_true", help="discard existing results in --out")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    return p


def ci95(values: np.ndarray) -> float:
    """Half-width of the 95% confidence interval of the mean (Student t)."""
    from scipy import stats

    n = len(values)
    if n < 2:
        return float("nan")
    return float(stats.t.ppf(0.975, n - 1) * np.std(values, ddof=1) / math.sqrt(n))


def policies_from_args(args) -> list:
    from agents.policies import baseline_policy, load_trained_policy

    specs = [baseline_policy("Reference", "reference"), baseline_policy("DOBC", "dobc")]
    for name, path in (
        ("Residual-DOBC", args.residual_dobc),
        ("Residual-Reference", args.residual_reference),
    ):
        if path is not None and str(path) not in ("", "."):
            specs.append(load_trained_policy(path, name=name))
    if args.scratch is not None:
        specs.append(load_trained_policy(args.scratch, name="PPO-scratch"))
    return specs


def fingerprint(args, specs) -> str:
    """Identifies a configuration: the same arguments and the same model files give the same hash."""
    h = hashlib.sha256()
    h.update(json.dumps({"episodes": args.episodes, "max_steps": args.max_episode_steps}).encode())
    for spec in specs:
        h.update(spec.name.encode())
        h.update(json.dumps(spec.residual, sort_keys=True).encode())
        if spec.source.endswith(".zip"):
            h.update(Path(spec.source).read_bytes())
    return h.hexdigest()[:16]


def run_block(scenario: str, spec, seeds: list[int], max_steps: int | None, trace: bool = False):
    """Episodes of one policy on one scenario: returns the episode records (and a trace of episode 0)."""
    from agents.ppo import evaluate_episodes
    from agents.vec_env import make_sb3_vec_env

    env_id, kwargs, _ = SCENARIOS[scenario]
    env_kwargs = dict(kwargs)
    if max_steps is not None:
        env_kwargs["max_episode_steps"] = max_steps
    venv = make_sb3_vec_env(env_id, len(seeds), base=spec.base, env_kwargs=env_kwargs, **spec.residual)
    expected = getattr(spec.act, "mean", None)
    if expected is not None and expected.shape != venv.observation_space.shape:
        from agents.model_io import ModelLoadError

        raise ModelLoadError(
            f"{spec.source} was trained on observations of size {expected.shape[0]}, "
            f"the environment gives {venv.observation_space.shape[0]}: retrain it with this version"
        )

    def act(obs):
        if spec.act is None:
            return np.zeros((obs.shape[0], 4), dtype=np.float32)
        return spec.act(obs)

    rows: list[tuple] = []
    open_episode = [bool(trace)]

    def record_first(env, dones) -> None:  # the first episode (env 0), while it runs
        if not open_episode[0]:
            return
        if dones is not None and dones[0]:
            open_episode[0] = False
            return
        inner = env.venv
        t = 0.0 if dones is None else float(inner._ctrl_step[0] * inner.ctrl_dt)
        rows.append((t, inner.states[0].copy(), inner.references[0, 0].copy()))

    records = evaluate_episodes(venv, act, seeds, on_step=record_first if trace else None)
    trajectory = None
    if trace:
        trajectory = {
            "t": np.array([r[0] for r in rows]),
            "x": np.array([r[1] for r in rows]),
            "ref": np.array([r[2] for r in rows]),
        }
    return records, trajectory


def load_done(path: Path, print_key: str) -> tuple[list[dict], str | None]:
    if not path.exists():
        return [], None
    with path.open() as fh:
        lines = fh.read().splitlines()
    if not lines or not lines[0].startswith("# fingerprint "):
        return [], "unknown"
    found = lines[0].split()[-1]
    rows = list(csv.DictReader(lines[1:]))
    return rows, found


def write_episodes(path: Path, key: str, rows: list[dict]) -> None:
    from uav_payload_env.io import atomic_write_text

    out = io.StringIO()
    out.write(f"# fingerprint {key}\n")
    writer = csv.DictWriter(out, fieldnames=EPISODE_FIELDS, extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow(row)
    atomic_write_text(path, out.getvalue())


def summarize(rows: list[dict], scenarios: list[str], policy_names: list[str]) -> list[dict]:
    """One row per (scenario, policy): means, 95% CIs and changes against Reference and DOBC."""
    table = []
    for scenario in scenarios:
        means = {}
        for name in policy_names:
            block = [r for r in rows if r["scenario"] == scenario and r["policy"] == name]
            if not block:
                continue
            entry = {"scenario": scenario, "policy": name, "episodes": len(block)}
            for key in METRICS:
                values = np.array([float(r[key]) for r in block])
                entry[f"{key}_mean"] = float(values.mean())
                entry[f"{key}_ci95"] = ci95(values)
            means[name] = entry
            table.append(entry)
        for entry in (e for e in table if e["scenario"] == scenario):
            for ref_name, tag in (("Reference", "vs_reference"), ("DOBC", "vs_dobc")):
                for key in ("iae", "ise", "itae"):
                    base = means.get(ref_name, {}).get(f"{key}_mean")
                    entry[f"{key}_{tag}_pct"] = 100.0 * (entry[f"{key}_mean"] - base) / base if base else float("nan")
    return table


def write_summary(out: Path, table: list[dict]) -> None:
    from uav_payload_env.io import atomic_write_text

    fields = ["scenario", "policy", "episodes"]
    for key in METRICS:
        fields += [f"{key}_mean", f"{key}_ci95"]
    for tag in ("vs_reference", "vs_dobc"):
        fields += [f"{k}_{tag}_pct" for k in ("iae", "ise", "itae")]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=fields)
    writer.writeheader()
    for entry in table:
        writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in entry.items() if k in fields})
    atomic_write_text(out / "summary.csv", buffer.getvalue())
    lines = [
        "# Benchmark",
        "",
        "Mean +- 95% confidence interval over the episodes; change in % against Reference and DOBC.",
        "",
    ]
    for scenario in dict.fromkeys(e["scenario"] for e in table):
        lines += [f"## {scenario}: {SCENARIOS[scenario][2]}", ""]
        lines += [
            "| policy | IAE [m s] | ISE [m^2 s] | ITAE [m s^2] | RMSE [m] | max swing [deg] | effort [s] | failure rate | IAE vs Ref | IAE vs DOBC | ISE vs DOBC | ITAE vs DOBC |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for e in (e for e in table if e["scenario"] == scenario):
            cells = [e["policy"]]
            for key, fmt in (
                ("iae", ".3f"),
                ("ise", ".3f"),
                ("itae", ".2f"),
                ("rmse", ".3f"),
                ("max_swing_deg", ".1f"),
                ("control_effort", ".3f"),
                ("failed", ".2f"),
            ):
                cells.append(f"{e[f'{key}_mean']:{fmt}} +- {e[f'{key}_ci95']:{fmt}}")
            for key in (
                "iae_vs_reference_pct",
                "iae_vs_dobc_pct",
                "ise_vs_dobc_pct",
                "itae_vs_dobc_pct",
            ):
                cells.append(f"{e[key]:+.1f}%")
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    atomic_write_text(out / "summary.md", "\n".join(lines) + "\n")


def plot_metrics(out: Path, table: list[dict], scenario: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    entries = [e for e in table if e["scenario"] == scenario]
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.6))
    names = [e["policy"] for e in entries]
    for ax, (key, label) in zip(
        axes,
        (
            ("iae", "IAE [m s]"),
            ("ise", "ISE [m^2 s]"),
            ("itae", "ITAE [m s^2]"),
            ("failed", "failure rate"),
        ),
        strict=True,
    ):
        ax.bar(
            range(len(entries)),
            [e[f"{key}_mean"] for e in entries],
            yerr=[np.nan_to_num(e[f"{key}_ci95"]) for e in entries],
            capsize=4,
            color=[f"C{i}" for i in range(len(entries))],
        )
        ax.set_xticks(range(len(entries)), names, rotation=30, ha="right", fontsize=8)
        ax.set_title(label)
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(f"{scenario}: {SCENARIOS[scenario][2]} (mean, 95% CI)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / f"metrics_{scenario}.png", dpi=100)
    plt.close(fig)


def plot_trajectories(out: Path, scenario: str, traces: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.2))
    first = max(traces.values(), key=lambda tr: len(tr["t"]))  # a failed episode ends early
    ax1.plot(first["ref"][:, 0], first["ref"][:, 1], "c--", lw=2, label="reference")
    for i, (name, tr) in enumerate(traces.items()):
        ax1.plot(tr["x"][:, 0], tr["x"][:, 1], color=f"C{i}", label=name)
        err = np.linalg.norm(tr["ref"] - tr["x"][:, :3], axis=1)
        ax2.plot(tr["t"], err, color=f"C{i}", label=name)
    ax1.set_xlabel("x [m]")
    ax1.set_ylabel("y [m]")
    ax1.set_title("UAV path (top view)")
    ax1.axis("equal")
    ax1.legend(fontsize=8)
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("||r_d - r|| [m]")
    ax2.set_title("position error, first episode")
    ax2.grid(True, alpha=0.3)
    fig.suptitle(f"{scenario}: {SCENARIOS[scenario][2]}", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / f"trajectory_{scenario}.png", dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.episodes < 2:
        parser.error(f"--episodes must be >= 2 (for a confidence interval), got {args.episodes}")
    if args.max_episode_steps is not None and args.max_episode_steps < 2:
        parser.error(f"--max-episode-steps must be >= 2, got {args.max_episode_steps}")
    scenarios = list(SCENARIOS) if args.scenarios == "all" else [s.strip() for s in args.scenarios.split(",")]
    unknown = [s for s in scenarios if s not in SCENARIOS]
    if unknown:
        parser.error(f"unknown scenarios {unknown}; available: {', '.join(SCENARIOS)}")
    from agents.model_io import ModelLoadError
    from agents.normalization import NormalizationError

    try:
        specs = policies_from_args(args)
    except (ModelLoadError, NormalizationError) as exc:
        parser.error(str(exc))
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    key = fingerprint(args, specs)
    rows, found = load_done(out / "episodes.csv", key)
    if found is not None and found != key:
        if not args.overwrite:
            parser.error(
                f"{out} holds results of another configuration (fingerprint {found}, this one {key}); "
                "pass --overwrite to discard them or choose another --out"
            )
        rows = []
    elif args.overwrite:
        rows = []
    seeds = [BENCH_SEED_BASE + i for i in range(args.episodes)]
    done = {(r["scenario"], r["policy"]) for r in rows}
    rows = [r for r in rows if r["scenario"] in scenarios]
    start = time.time()
    blocks = [(s, spec) for s in scenarios for spec in specs]
    traces: dict[str, dict] = {s: {} for s in scenarios}
    try:
        from tqdm import tqdm

        progress = tqdm(blocks, desc="benchmark", unit="block", file=sys.stdout, disable=None)
    except ImportError:
        progress = blocks
    from agents.model_io import ModelLoadError

    for scenario, spec in progress:
        want_trace = not args.no_plots
        if (scenario, spec.name) in done and not want_trace:
            continue
        try:
            if (scenario, spec.name) in done:  # finished before an interruption: only its trace again
                _, trace = run_block(scenario, spec, seeds[:1], args.max_episode_steps, trace=True)
            else:
                records, trace = run_block(scenario, spec, seeds, args.max_episode_steps, trace=want_trace)
                for i, rec in enumerate(records):
                    rows.append({"scenario": scenario, "policy": spec.name, "episode": i, **rec})
                write_episodes(out / "episodes.csv", key, rows)  # after every block: a restart reuses it
        except ModelLoadError as exc:
            parser.error(str(exc))
        if trace is not None:
            traces[scenario][spec.name] = trace
    names = [spec.name for spec in specs]
    table = summarize(rows, scenarios, names)
    write_summary(out, table)
    if not args.no_plots:
        for scenario in scenarios:
            plot_metrics(out, table, scenario)
            if traces[scenario]:
                plot_trajectories(out, scenario, traces[scenario])
    from uav_payload_env import __version__
    from uav_payload_env.io import atomic_write_text

    record = {
        "command": " ".join(["python benchmark.py", *(argv if argv is not None else sys.argv[1:])]),
        "fingerprint": key,
        "seeds": seeds,
        "scenarios": {
            s: {
                "env_id": SCENARIOS[s][0],
                "kwargs": SCENARIOS[s][1],
                "description": SCENARIOS[s][2],
            }
            for s in scenarios
        },
        "policies": [{"name": s.name, "base": s.base, "residual": s.residual, "source": s.source} for s in specs],
        "wall_time_s": round(time.time() - start, 1),
        "versions": {
            "uav_payload_env": __version__,
            "python": platform.python_version(),
            "numpy": np.__version__,
        },
        "platform": platform.platform(),
    }
    atomic_write_text(out / "run.json", json.dumps(record, indent=2) + "\n")
    print((out / "summary.md").read_text())
    print(f"wrote {out} in {record['wall_time_s']} s")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    raise SystemExit(main())
