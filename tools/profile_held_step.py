"""Where the adapter's compiled agent step spends its time, by function, sampled with Linux `perf`.

    python tools/profile_held_step.py [--seconds 15] [--threads 1]   # needs `perf`; about 2-3 min

A child process compiles every kernel afresh (an empty NUMBA_CACHE_DIR, so that the code's LLVM
modules are at hand), writes the start address of every compiled function, then steps the adapter's
default agent step (16 envs of `UAVPayloadRandomized-v0`, the setpoint residual over DOBC-tuned held
5 control steps, actions U(-0.3, 0.3) from a fixed seed) in a loop while `perf record -p` samples it
at 4 kHz. Numba's JIT code has no symbols for perf, so each sample's address is assigned to the
compiled function with the nearest start below it; samples in named code (libm's sincos, tanh,
CPython, numpy) keep perf's name. Functions that numba inlines are counted in their caller. The
groups printed are shares of all samples and of the samples in compiled code (libm calls made from
it included); "other" is the Python around the call and what it calls (numpy, the Dryden noise).
"""

from __future__ import annotations

import argparse
import bisect
import collections
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_CHILD = r"""
import json, sys, time
import numpy as np
from numba.core.registry import CPUDispatcher
from agents.vec_env import make_sb3_vec_env

out, threads, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
kwargs = {"residual": "setpoint", "action_repeat": 5, "include_d_hat": True, "include_d_hat_rate": True}
actions = np.random.default_rng(0).uniform(-0.3, 0.3, (200, 16, 6)).astype(np.float32)
venv = make_sb3_vec_env("UAVPayloadRandomized-v0", 16, base="dobc-tuned", seed=0,
                        env_kwargs={"num_threads": threads}, **kwargs)
venv.reset()
for a in actions:
    venv.step(a)
seen, addresses = set(), {}

def walk(library):
    if id(library) in seen:
        return
    seen.add(id(library))
    module = getattr(library, "_final_module", None)
    for function in (module.functions if module is not None else ()):
        if not function.is_declaration:
            address = library.get_pointer_to_function(function.name)
            if address:
                addresses[function.name] = address
    for linked in getattr(library, "_linking_libraries", ()):
        walk(linked)

for name, module in list(sys.modules.items()):
    if name.split(".")[0] in ("agents", "baselines", "uav_payload_env"):
        for value in list(vars(module).values()):
            if isinstance(value, CPUDispatcher):
                for overload in value.overloads.values():
                    walk(overload.library)
with open(out, "w") as f:
    json.dump(addresses, f)
print("ready", flush=True)
end = time.time() + seconds
while time.time() < end:
    for a in actions:
        venv.step(a)
"""

# (group, substrings of a function's name): the first group that matches takes the sample.
GROUPS = [
    ("plant: RK5 of the 8-DOF model (dynamics._integrate; libm sincos)", ("dynamics10_integrate", "__sincos")),
    (
        "observer: its RK5 between samples (_observer_update_row, policy_observe_row)",
        ("_observer_update_row", "policy_observe_row"),
    ),
    (
        "controller: the control law (Eqs. 25-28; libm tanh, expm1, asin, sin, cos)",
        (
            "_control_law_row",
            "_solve_third_unknown",
            "policy_command_row",
            "bias_vector",
            "mass_matrix",
            "generalized_forces",
            "input_to_action_row",
            "__tanh",
            "__expm1",
            "asin",
            "__sin_",
            "__cos_",
        ),
    ),
    ("wind: fused Dryden and gusts (wind_substeps_row, dryden_step)", ("wind_substeps_row", "dryden_step", "_gust")),
    (
        "environment: reward, metrics, observation (step_rows, action_to_input_into)",
        ("step_rows", "action_to_input_into"),
    ),
    ("the held step's loop body (held_step_batch and its parallel loop)", ("__numba_parfor_gufunc", "held_step_batch")),
    ("numba runtime: reference counts, allocations (NRT_*)", ("NRT_", "nrt_")),
]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=15.0, help="seconds sampled (default 15)")
    parser.add_argument("--threads", type=int, default=1, help="numba threads of the env (default 1)")
    args = parser.parse_args(argv)
    if shutil.which("perf") is None:
        parser.error("needs Linux `perf` on PATH")
    with tempfile.TemporaryDirectory() as work:
        work = Path(work)
        env = {**os.environ, "NUMBA_CACHE_DIR": str(work / "cache"), "PYTHONPATH": str(ROOT)}
        addresses_file = work / "addresses.json"
        child = subprocess.Popen([sys.executable, "-c", _CHILD, str(addresses_file), str(args.threads),
                                  str(args.seconds + 30)], cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True)  # fmt: skip
        try:
            if child.stdout.readline().strip() != "ready":
                raise RuntimeError("the child process did not get ready")
            time.sleep(1.0)
            data = work / "perf.data"
            subprocess.run(["perf", "record", "-q", "-F", "4000", "-p", str(child.pid), "-o", str(data), "--",
                            "sleep", str(args.seconds)], check=True, capture_output=True)  # fmt: skip
        finally:
            child.kill()
            child.wait()
        script = subprocess.run(["perf", "script", "-i", str(data), "-F", "ip,sym"], capture_output=True, text=True,
                                check=True).stdout  # fmt: skip
        addresses = json.loads(addresses_file.read_text())
    functions = sorted((address, name) for name, address in addresses.items())
    starts = [address for address, _ in functions]
    counts: collections.Counter[str] = collections.Counter()
    total = 0
    for line in script.splitlines():
        fields = line.split(None, 1)
        if not fields:
            continue
        total += 1
        name = fields[1].strip() if len(fields) > 1 else ""
        if not name or name == "[unknown]":
            k = bisect.bisect_right(starts, int(fields[0], 16)) - 1
            name = functions[k][1] if k >= 0 else ""
        group = next((g for g, keys in GROUPS if any(key in name for key in keys)), None)
        counts[group or "other"] += 1
    compiled = total - counts["other"]
    print(f"{total:,d} samples at 4 kHz over {args.seconds:g} s, {args.threads} numba thread(s); "
          f"{100 * compiled / total:.1f} % in compiled code")  # fmt: skip
    for group, _ in [*GROUPS, ("other", ())]:
        n = counts[group]
        share = "" if group == "other" else f"{100 * n / compiled:5.1f} % of compiled"
        label = "other: the Python around the call, numpy, CPython" if group == "other" else group
        print(f"  {100 * n / total:5.1f} % of samples  {share:19s}  {label}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
