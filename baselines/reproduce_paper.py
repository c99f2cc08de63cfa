"""Reproduce Figures 2-3 and Table 1 of the paper with the nonlinear RK5 model.

    python -m baselines.reproduce_paper --out results/paper

Simulates the default mission (uav_payload_env.trajectories.paper_mission) with the paper's
parameters, constant wind (2, 1, 0) m/s and drag coefficients, RK5 at 2 ms, once with the
Reference controller and once with the DOBC ("Observed") controller, and writes metrics.csv,
eigenvalues.csv, fig2_positions.png, fig3_disturbances.png and run.json into --out.
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from baselines.cli import StopControl, invoked_as, output_directory, quiet_interrupt
from uav_payload_env import __version__
from uav_payload_env.bounds import MAX_MISSION_STEPS
from uav_payload_env.io import atomic_write_text, prepare_output_dir
from uav_payload_env.metrics import iae, ise, itae
from uav_payload_env.params import UAVParams
from uav_payload_env.simulation import SimulationResult, simulate
from uav_payload_env.trajectories import paper_mission
from uav_payload_env.wind.models import ConstantWind

from .controllers import DOBCController, ReferenceController
from .observer import PAPER_EIGENVALUES, PAPER_L, error_dynamics_eigenvalues

PAPER_TABLE_1 = {
    "Reference": {"IAE": 2.0426e1, "ISE": 1.8205e1, "ITAE": 1.4817e2},
    "Observed": {"IAE": 1.6018e1, "ISE": 1.6317e1, "ITAE": 1.3737e2},
}
OUTPUT_FILES = (
    "metrics.csv",
    "eigenvalues.csv",
    "fig2_positions.png",
    "fig3_disturbances.png",
    "run.json",
)


def run(duration: float | None, sim_dt: float, ctrl_dt: float) -> dict[str, SimulationResult]:
    """Simulate both conditions on the same mission and wind."""
    params = UAVParams()
    mission = paper_mission()
    results = {}
    for name, controller in (
        ("Reference", ReferenceController(params)),
        ("Observed", DOBCController(params, sim_dt=sim_dt)),
    ):
        results[name] = simulate(
            controller,
            mission,
            ConstantWind(params.wind),
            params,
            t_final=duration,
            sim_dt=sim_dt,
            ctrl_dt=ctrl_dt,
        )
    return results


def metrics_rows(results: dict[str, SimulationResult]) -> list[dict]:
    rows = []
    for name, r in results.items():
        e = r.position_error
        rows.append({"condition": name, "IAE": iae(r.t, e), "ISE": ise(r.t, e), "ITAE": itae(r.t, e)})
    ref, obs = rows
    rows.append(
        {
            "condition": "change_percent",
            **{k: 100.0 * (obs[k] - ref[k]) / ref[k] for k in ("IAE", "ISE", "ITAE")},
        }
    )
    return rows


def write_metrics(path: Path, rows: list[dict]) -> None:
    lines = ["condition,IAE,ISE,ITAE"] + [
        f"{r['condition']},{r['IAE']:.6g},{r['ISE']:.6g},{r['ITAE']:.6g}" for r in rows
    ]
    atomic_write_text(path, "\n".join(lines) + "\n")


def eigenvalue_table() -> list[tuple[complex, complex]]:
    """Computed eigenvalues of -L B_d for Eq. 32, each paired with a reported one.

    Greedy pairing, closest first, with a distance that weighs the imaginary part ten times the
    real part, so that conjugate pairs are matched by their frequency.
    """
    ours = list(error_dynamics_eigenvalues(PAPER_L))
    paper = list(PAPER_EIGENVALUES)
    pairs = []
    while ours:
        cost, i, j = min(
            (10 * abs(a.imag - b.imag) + abs(a.real - b.real), i, j)
            for i, a in enumerate(ours)
            for j, b in enumerate(paper)
        )
        pairs.append((ours.pop(i), paper.pop(j)))
    return sorted(pairs, key=lambda ab: (ab[1].real, ab[1].imag))


def write_eigenvalues(path: Path) -> None:
    lines = ["index,computed_real,computed_imag,paper_real,paper_imag,abs_difference"]
    for i, (a, b) in enumerate(eigenvalue_table()):
        lines.append(f"{i + 1},{a.real:.4f},{a.imag:.4f},{b.real:.2f},{b.imag:.2f},{abs(a - b):.4f}")
    atomic_write_text(path, "\n".join(lines) + "\n")


def plot_positions(path: Path, results: dict[str, SimulationResult]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(12, 8))
    styles = {"Reference": dict(color="tab:red"), "Observed": dict(color="tab:blue")}
    labels = ("x [m]", "y [m]", "z [m] (k down)")
    for i in range(3):
        ax = fig.add_subplot(2, 2, i + 1)
        r0 = next(iter(results.values()))
        ax.plot(r0.t, r0.reference[:, 0, i], "c--", label="desired")
        for name, r in results.items():
            ax.plot(r.t, r.x[:, i], label=name, **styles[name])
        ax.set_xlabel("t [s]")
        ax.set_ylabel(labels[i])
        ax.set_title(f"({'abc'[i]}) UAV position {labels[i][0]}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    ax = fig.add_subplot(2, 2, 4, projection="3d")
    r0 = next(iter(results.values()))
    ax.plot(r0.reference[:, 0, 0], r0.reference[:, 0, 1], -r0.reference[:, 0, 2], "c--", label="desired")
    for name, r in results.items():
        ax.plot(r.x[:, 0], r.x[:, 1], -r.x[:, 2], label=f"UAV ({name})", **styles[name])
        ax.plot(
            r.payload[:, 0],
            r.payload[:, 1],
            -r.payload[:, 2],
            ls=":",
            label=f"payload ({name})",
            **styles[name],
        )
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("altitude -z [m]")
    ax.set_title("(d) UAV and payload paths")
    ax.legend(fontsize=7)
    fig.suptitle("Paper mission, constant wind (2, 1, 0) m/s, RK5 at 2 ms")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_disturbances(path: Path, result: SimulationResult) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(12, 8), sharex=True)
    names = ("i", "j", "k")
    for col, body in enumerate(("UAV", "payload")):
        for row in range(3):
            ax = axes[row, col]
            idx = 3 * col + row
            ax.plot(result.t, result.d[:, idx], "k--", label="applied drag")
            ax.plot(result.t, result.d_hat[:, idx], "tab:blue", label="observer estimate")
            ax.set_ylabel(f"d_{'vp'[col]},{names[row]} [N]")
            ax.set_title(f"({'acebdf'[3 * col + row]}) {body}, {names[row]} direction")
            ax.grid(True, alpha=0.3)
            if row == 2:
                ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(
        "Disturbances applied (wind drag, Eq. 31) and estimated (Eq. 18), Observed case.\n"
        "The k components of UAV and payload cannot be separated by the linear model (rank B_d = 5): only their sum is estimated."
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=invoked_as(None, "baselines.reproduce_paper", "uav-reproduce"),
        description="Reproduce Table 1 and Figures 2-3 of the paper (Reference vs Observed/DOBC).",
    )
    parser.add_argument("--out", required=True, type=output_directory, help="output directory (created if missing)")
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        help="simulated time [s] (default: the whole 20 s mission)",
    )
    parser.add_argument("--sim-dt", type=float, default=0.002, help="RK5 step [s] (default: 0.002, the paper's)")
    parser.add_argument(
        "--ctrl-dt",
        type=float,
        default=0.002,
        help="control period [s], a multiple of --sim-dt (default: 0.002)",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace existing result files in --out")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    for name in ("duration", "sim_dt", "ctrl_dt"):
        value = getattr(args, name)
        if value is not None and not (np.isfinite(value) and value > 0):
            parser.error(f"--{name.replace('_', '-')} must be a positive number, got {value}")
    if (
        round(args.ctrl_dt / args.sim_dt) < 1
        or abs(round(args.ctrl_dt / args.sim_dt) * args.sim_dt - args.ctrl_dt) > 1e-12
    ):
        parser.error(f"--ctrl-dt {args.ctrl_dt} must be a whole multiple of --sim-dt {args.sim_dt}")
    duration = paper_mission().duration if args.duration is None else args.duration
    if duration < args.ctrl_dt:  # the metrics need two samples
        parser.error(f"--duration {duration:g} s must be at least --ctrl-dt {args.ctrl_dt:g} s")
    if duration / args.sim_dt > MAX_MISSION_STEPS:  # hours of NumPy integration, with no output until the end
        parser.error(f"--duration / --sim-dt = {duration:g} / {args.sim_dt:g} s is {duration / args.sim_dt:.3g} RK5 "
                     f"steps, beyond the limit of {MAX_MISSION_STEPS:,} (uav_payload_env.bounds)")  # fmt: skip
    try:
        out = prepare_output_dir(args.out, OUTPUT_FILES, overwrite=args.overwrite)
    except FileExistsError as exc:
        parser.error(str(exc))
    start = time.perf_counter()
    control = StopControl()
    with control.installed():
        # numba compiles or loads its kernels at their first call, and llvmlite's finalizers that
        # run meanwhile print a KeyboardInterrupt raised in them as "Exception ignored" and drop it
        # (a Ctrl-C then did nothing): a two-step run loads them with the signal held, which is
        # raised after it.
        with control.deferred():
            run(2 * args.ctrl_dt, args.sim_dt, args.ctrl_dt)
        results = run(args.duration, args.sim_dt, args.ctrl_dt)
    rows = metrics_rows(results)
    write_metrics(out / "metrics.csv", rows)
    write_eigenvalues(out / "eigenvalues.csv")
    plot_positions(out / "fig2_positions.png", results)
    plot_disturbances(out / "fig3_disturbances.png", results["Observed"])
    params = UAVParams()
    ref_ctrl = ReferenceController(params)
    record = {
        "command": " ".join(["python -m baselines.reproduce_paper", *(argv if argv is not None else sys.argv[1:])]),
        "params": params.to_dict(),
        "mission": paper_mission().to_dict(),
        "wind": ConstantWind(params.wind).to_dict(),
        "sim_dt": args.sim_dt,
        "ctrl_dt": args.ctrl_dt,
        "duration": float(results["Observed"].t[-1]),
        "integrator": "fixed-step RK5, Dormand-Prince fifth-order solution",
        "gains": {k: v for k, v in vars(ref_ctrl.gains).items()},
        "actuator_limits": {k: v for k, v in vars(ref_ctrl.limits).items()},
        "observer_L": PAPER_L.tolist(),
        "seed": 0,
        "status": {k: r.status for k, r in results.items()},
        "metrics": rows,
        "paper_table_1": PAPER_TABLE_1,
        "versions": {
            "uav_payload_env": __version__,
            "python": platform.python_version(),
            "numpy": np.__version__,
        },
        "wall_time_s": round(time.perf_counter() - start, 2),
    }
    atomic_write_text(out / "run.json", json.dumps(record, indent=2) + "\n")
    with (out / "metrics.csv").open() as fh:
        table = list(csv.reader(fh))
    print(f"wrote {', '.join(OUTPUT_FILES)} to {out} in {record['wall_time_s']} s")
    for row in table:
        print("  " + "  ".join(f"{c:>14}" for c in row))
    return 0


main = quiet_interrupt(main, "no result file was written (they are written at the end)")

if __name__ == "__main__":
    raise SystemExit(main())
