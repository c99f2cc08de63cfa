"""The benchmark's tables and figures, from the entries of `agents.evaluation.summarize`.

Every figure draws a policy in the same colour (`policy_colors`): the shipped rows have fixed ones,
any other label the next of a fixed list, in the order of the sorted labels.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

__all__ = ["compact_table", "plot_metrics", "plot_trajectories", "policy_colors", "write_summary"]

_COLUMNS = (("iae", ".3f"), ("iae_mission", ".3f"), ("ise", ".3f"), ("itae", ".2f"), ("rmse", ".3f"),
            ("max_swing_deg", ".1f"), ("control_effort", ".3f"), ("return", ".1f"))  # fmt: skip
_CHANGES = ("iae_vs_reference_pct", "iae_vs_dobc_pct", "iae_vs_dobc_tuned_pct", "ise_vs_dobc_tuned_pct",
            "itae_vs_dobc_tuned_pct")  # fmt: skip


# The benchmark's rows, in a fixed order, with a colour each (matplotlib's tab10, chosen so that the
# tuned DOBC and its residual, the main comparison, are blue and orange) and a short name for the
# compact table.
SHIPPED_POLICIES = {
    "Reference": ("#7f7f7f", "Ref"),
    "Reference-tuned": ("#bcbd22", "Ref-t"),
    "DOBC": ("#2ca02c", "DOBC"),
    "DOBC-tuned": ("#1f77b4", "DOBC-t"),
    "DOBC-oracle": ("#9467bd", "Oracle"),
    "Residual-DOBC-tuned": ("#ff7f0e", "R/DOBC-t"),
    "Residual-Reference-tuned": ("#e377c2", "R/Ref-t"),
    "PPO-scratch": ("#d62728", "PPO"),
}
# Colours of other labels (a user's --policy rows), in turn (tab20b and tab20c's dark shades).
OTHER_COLORS = ("#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd", "#e6550d", "#31a354",
                "#756bb1", "#636363")  # fmt: skip


def policy_colors(labels) -> dict[str, str]:
    """A colour for each policy label: the shipped rows' fixed ones, then OTHER_COLORS in turn for
    the other labels, sorted (so the same labels get the same colours in every figure of a run)."""
    labels = list(labels)
    others = sorted(set(labels) - set(SHIPPED_POLICIES))
    colors = {name: color for name, (color, _) in SHIPPED_POLICIES.items()}
    colors.update({name: OTHER_COLORS[i % len(OTHER_COLORS)] for i, name in enumerate(others)})
    return {name: colors[name] for name in dict.fromkeys(labels)}


def _iae_cell(iae, failed) -> str:
    """Mean IAE with 3 significant digits (at least the units), and the failure rate when not 0."""
    iae, failed = float(iae), float(failed)
    if not math.isfinite(iae):
        text = "n/a"
    else:
        text = f"{iae:.{max(0, 2 - int(math.floor(math.log10(abs(iae)))))}f}" if iae else "0"
    return text + (f" F{100 * failed:.0f}%" if failed > 0 else "")


def _short_names(policies: list[str]) -> dict[str, str]:
    """The column heading of each policy: the shipped rows' short names, another label as it is
    (cut to 12 characters, numbered if two cuts are the same)."""
    short = {}
    for name in policies:
        abbreviation = SHIPPED_POLICIES[name][1] if name in SHIPPED_POLICIES else name
        if len(abbreviation) > 12:
            abbreviation = abbreviation[:11] + "~"
        taken, k = set(short.values()), 2
        candidate = abbreviation
        while candidate in taken:
            candidate, k = f"{abbreviation[:10]}{k}", k + 1
        short[name] = candidate
    return short


def compact_table(table: list[dict], not_realizable=frozenset(), width: int = 100) -> list[str]:
    """The benchmark at a glance: one row per scenario, one column per policy, each cell the mean
    IAE and, when not 0, the failure rate (`0.193`, `4.05 F100%`), in lines of at most `width`
    characters (the policies split into several tables if they do not fit in one), then a legend
    of the short names.

    Args:
        table: entries with scenario, policy, iae_mean and failed_mean (`agents.evaluation.summarize`,
            or the rows of summary.csv as strings).
        not_realizable: policies marked with `*`.
    """
    scenarios = list(dict.fromkeys(e["scenario"] for e in table))
    policies = list(dict.fromkeys(e["policy"] for e in table))
    cells = {(e["scenario"], e["policy"]): _iae_cell(e["iae_mean"], e["failed_mean"]) for e in table}
    short = _short_names(policies)
    heading = {p: short[p] + ("*" if p in not_realizable else "") for p in policies}
    first = max(len("scenario"), *(len(s) for s in scenarios))
    widths = {p: max(len(heading[p]), *(len(cells.get((s, p), "-")) for s in scenarios)) for p in policies}
    groups, group, used = [], [], first
    for p in policies:
        if group and used + 2 + widths[p] > width:
            groups.append(group)
            group, used = [], first
        group.append(p)
        used += 2 + widths[p]
    groups.append(group)
    lines = ["mean IAE [m s] per scenario; F: failure rate, when not 0"]
    for group in groups:
        lines.append("")
        lines.append("scenario".ljust(first) + "".join("  " + heading[p].rjust(widths[p]) for p in group))
        for s in scenarios:
            lines.append(s.ljust(first) + "".join("  " + cells.get((s, p), "-").rjust(widths[p]) for p in group))
    legend = [f"{short[p]} = {p}" for p in policies if short[p] != p]
    if any(p in not_realizable for p in policies):
        legend.append("*: not realizable (uses the true disturbance)")
    if legend:
        lines.append("")
        line = ""
        for item in legend:  # whole items per line
            if line and len(line) + 2 + len(item) + 1 > width:
                lines.append(line + ",")
                line = item
            else:
                line = f"{line}, {item}" if line else item
        lines.append(line)
    return lines


def _cell(entry: dict, key: str, fmt: str) -> str:
    mean = entry.get(f"{key}_mean")
    if mean is None:
        return "n/a"
    ci = entry.get(f"{key}_ci95", math.nan)
    return f"{mean:{fmt}}" if not math.isfinite(ci) else f"{mean:{fmt}} +- {ci:{fmt}}"


def _pct(value) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:+.1f}%"


def write_summary(out: Path, table: list[dict], not_realizable: set[str] = frozenset()) -> None:
    """summary.csv (every field of the entries) and summary.md (one table per scenario, by rank)."""
    from uav_payload_env.io import atomic_write_text
    from uav_payload_env.scenarios import SCENARIOS

    fields = list(dict.fromkeys(k for entry in table for k in entry))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=fields)
    writer.writeheader()
    for entry in table:
        writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in entry.items()})
    atomic_write_text(out / "summary.csv", buffer.getvalue())
    lines = [
        "# Benchmark",
        "",
        "Mean +- 95% confidence interval over the episodes (Student t); failure rate with its Wilson 95%",
        "interval. Rows are ranked by failure rate first, then by mission IAE (the IAE with a crashed",
        "episode's remaining mission time charged at the position-error bound), so a policy that crashes",
        "never ranks above one that flies the mission. Changes in % of the mean against Reference, DOBC and",
        "DOBC-tuned on the same episodes."
        + (" *: not realizable (uses the true disturbance)." if not_realizable else ""),
        "",
    ]
    for scenario in dict.fromkeys(e["scenario"] for e in table):
        description = SCENARIOS[scenario].description if scenario in SCENARIOS else ""
        lines += [f"## {scenario}: {description}", ""]
        lines += [
            "| rank | policy | IAE [m s] | mission IAE [m s] | ISE [m^2 s] | ITAE [m s^2] | RMSE [m] | max swing [deg] "
            "| effort [s] | return | failure rate [95% CI] | IAE vs Ref | IAE vs DOBC | IAE vs DOBC-tuned "
            "| ISE vs DOBC-tuned | ITAE vs DOBC-tuned |",
            "|---" * 16 + "|",
        ]
        for e in sorted((e for e in table if e["scenario"] == scenario), key=lambda e: e["rank"]):
            name = e["policy"] + (" *" if e["policy"] in not_realizable else "")
            cells = [str(e["rank"]), name] + [_cell(e, k, f) for k, f in _COLUMNS]
            cells.append(f"{e['failed_mean']:.2f} [{e['failed_low']:.2f}, {e['failed_high']:.2f}]")
            cells += [_pct(e.get(k)) for k in _CHANGES]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    atomic_write_text(out / "summary.md", "\n".join(lines) + "\n")


def _save(fig, path: Path) -> None:
    """The figure as a PNG written whole or not at all (a full disk or a kill leaves the old file)."""
    from uav_payload_env.io import atomic_write_bytes

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    atomic_write_bytes(path, buffer.getvalue())


def plot_metrics(out: Path, table: list[dict], scenario: str, colors: dict[str, str] | None = None) -> None:
    """IAE and ISE (log scale, 95% CI), the IAE change against the tuned DOBC, and the failure rate.

    Args:
        colors: policy label -> colour (default: `policy_colors` of the table's policies).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from uav_payload_env.scenarios import SCENARIOS

    entries = sorted((e for e in table if e["scenario"] == scenario), key=lambda e: e["rank"])
    names = [e["policy"] for e in entries]
    x = np.arange(len(entries))
    colors = colors or policy_colors(e["policy"] for e in table)
    colors = [colors[name] for name in names]
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.8))
    for ax, (key, label) in zip(axes[:2], (("iae", "IAE [m s] (log)"), ("ise", "ISE [m^2 s] (log)")), strict=True):
        means = np.array([e[f"{key}_mean"] for e in entries])
        half = np.nan_to_num(np.array([e[f"{key}_ci95"] for e in entries]))
        low = np.minimum(half, means * 0.999)  # a log axis cannot draw below zero
        ax.bar(x, means, yerr=[low, half], capsize=3, color=colors)
        ax.set_yscale("log")
        ax.set_title(label)
    reference = "iae_vs_dobc_tuned_pct" if any(e["policy"] == "DOBC-tuned" for e in entries) else "iae_vs_dobc_pct"
    change = np.nan_to_num([e.get(reference, math.nan) for e in entries])
    axes[2].bar(x, change, color=colors)
    axes[2].axhline(0.0, color="k", lw=0.8)
    axes[2].set_title("IAE change vs " + ("DOBC-tuned" if reference.endswith("tuned_pct") else "DOBC") + " [%]")
    failed = np.array([e["failed_mean"] for e in entries])
    lows = np.array([e["failed_low"] for e in entries])
    highs = np.array([e["failed_high"] for e in entries])
    axes[3].bar(x, failed, yerr=[np.maximum(failed - lows, 0), np.maximum(highs - failed, 0)], capsize=3, color=colors)
    axes[3].set_ylim(0.0, 1.0)
    axes[3].set_title("failure rate (Wilson 95% CI)")
    for ax in axes:
        ax.set_xticks(x, names, rotation=35, ha="right", fontsize=8)
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(f"{scenario}: {SCENARIOS[scenario].description} (mean, 95% CI; ranked)", fontsize=10)
    fig.tight_layout()
    _save(fig, out / f"metrics_{scenario}.png")
    plt.close(fig)


def plot_trajectories(out: Path, scenario: str, traces: dict, colors: dict[str, str] | None = None) -> None:
    """Top view of the first episode of every policy, and its position error over time.

    Args:
        traces: policy label -> {"t", "x", "ref"} (`agents.evaluation.run_block`).
        colors: policy label -> colour (default: `policy_colors` of the traces' policies).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from uav_payload_env.scenarios import SCENARIOS

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.2))
    longest = max(traces.values(), key=lambda tr: len(tr["t"]))  # a failed episode ends early
    colors = colors or policy_colors(traces)
    ax1.plot(longest["ref"][:, 0], longest["ref"][:, 1], "k--", lw=1.5, label="reference")  # no policy's colour
    for name, tr in traces.items():
        ax1.plot(tr["x"][:, 0], tr["x"][:, 1], color=colors[name], label=name)
        ax2.plot(tr["t"], np.linalg.norm(tr["ref"] - tr["x"][:, :3], axis=1), color=colors[name], label=name)
    ax1.set_xlabel("x [m]")
    ax1.set_ylabel("y [m]")
    ax1.set_title("UAV path (top view)")
    ax1.axis("equal")
    ax1.legend(fontsize=7)
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("||r_d - r|| [m]")
    ax2.set_yscale("log")
    ax2.set_title("position error, first episode")
    ax2.grid(True, alpha=0.3)
    fig.suptitle(f"{scenario}: {SCENARIOS[scenario].description}", fontsize=10)
    fig.tight_layout()
    _save(fig, out / f"trajectory_{scenario}.png")
    plt.close(fig)
