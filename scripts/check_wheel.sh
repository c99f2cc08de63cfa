#!/usr/bin/env bash
# Build the wheel, install it in a clean virtual environment outside the checkout and check, from a
# directory that is not the checkout, that the installed package works on its own:
#   1. the build prints no deprecation warning about the license metadata;
#   2. no test, tool or docs package is installed, and every data file of the checkout under
#      agents/pretrained and baselines/tuned is installed, byte for byte;
#   3. gym.make + reset + a few steps on every id in uav_payload_env.ENV_IDS;
#   4. the paper reproduction (python -m baselines.reproduce_paper);
#   5. one benchmark episode with the shipped policies (python -m agents.benchmark); while that
#      module does not exist yet, a shipped policy is loaded and acts on one observation instead;
#   6. the console scripts whose target module exists answer --help.
# The sources are copied from `git ls-files` (tracked and untracked-but-not-ignored files), so a
# stale build/ directory or ignored files in the checkout cannot leak into the wheel.
#   TORCH_SPEC   torch requirement installed first (default: torch==2.13.0, the CPU build)
#   PYTHON       interpreter used to create the venv (default: python3)
#   KEEP_WORK=1  keep the temporary directory (its path is printed)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd -P)
PYTHON=${PYTHON:-python3}
TORCH_SPEC=${TORCH_SPEC:-torch==2.13.0}
START=$SECONDS

WORK=$(cd "$(mktemp -d "${TMPDIR:-/tmp}/uav-wheel-check.XXXXXX")" && pwd -P)
case "$WORK/" in
  "$ROOT"/*)
    echo "check_wheel: temporary directory $WORK is inside the checkout; set TMPDIR elsewhere" >&2
    exit 1
    ;;
esac
if [ "${KEEP_WORK:-0}" = 1 ]; then
  echo "check_wheel: keeping $WORK"
else
  trap 'rm -rf "$WORK"' EXIT
fi
step() { echo "check_wheel [$((SECONDS - START)) s]: $*"; }

step "copying the sources to $WORK/src"
mkdir -p "$WORK/src"
# --ignore-failed-read: a tracked file deleted in the working tree is skipped, as in a commit.
git -C "$ROOT" -c safe.directory="$ROOT" ls-files -z --cached --others --exclude-standard \
  | tar -C "$ROOT" --null --files-from=- --ignore-failed-read -cf - \
  | tar -C "$WORK/src" -xf -

step "creating the venv"
"$PYTHON" -m venv "$WORK/venv"
VPY="$WORK/venv/bin/python"
"$VPY" -m pip install --quiet --upgrade pip

step "building the wheel"
if ! "$VPY" -m pip wheel --verbose --no-deps --wheel-dir "$WORK/dist" "$WORK/src" >"$WORK/build.log" 2>&1; then
  tail -n 60 "$WORK/build.log" >&2
  echo "check_wheel: building the wheel failed" >&2
  exit 1
fi
if grep -iE "deprecat.*licen|licen.*deprecat|licen.*did not match|did not match.*licen" "$WORK/build.log" >&2; then
  echo "check_wheel: the build warns about the license metadata (lines above)" >&2
  exit 1
fi
WHEELS=("$WORK"/dist/uav_payload_env-*.whl)
if [ "${#WHEELS[@]}" -ne 1 ] || [ ! -f "${WHEELS[0]}" ]; then
  echo "check_wheel: expected one wheel in $WORK/dist, found: ${WHEELS[*]}" >&2
  exit 1
fi
WHEEL=${WHEELS[0]}
step "built $(basename "$WHEEL")"

step "installing $TORCH_SPEC, then the wheel with the rl extra"
"$VPY" -m pip install --quiet "$TORCH_SPEC"
"$VPY" -m pip install --quiet "$WHEEL[rl]"

# Everything below runs from an empty directory with a clean environment: nothing can be
# imported from the checkout.
mkdir -p "$WORK/run"
cd "$WORK/run"
unset PYTHONPATH
export MPLBACKEND=Agg

step "installed files"
git -C "$ROOT" -c safe.directory="$ROOT" -c core.quotePath=false ls-files --cached --others --exclude-standard -- agents/pretrained baselines/tuned \
  | while IFS= read -r path; do test ! -e "$ROOT/$path" || echo "$path"; done >"$WORK/data_files.txt"
"$VPY" - "$ROOT" "$WORK/data_files.txt" <<'PY'
import filecmp
import importlib.util
import sys
import sysconfig
from pathlib import Path

root, listing = Path(sys.argv[1]), Path(sys.argv[2])
site = Path(sysconfig.get_paths()["purelib"]).resolve()
errors = []
for name in ("uav_payload_env", "uav_payload_env.wind", "baselines", "agents"):
    origin = Path(importlib.util.find_spec(name).origin).resolve()
    if site not in origin.parents:
        errors.append(f"{name} is imported from {origin}, not from the venv's {site}")
for name in ("tests", "tools", "docs"):
    if (site / name).exists():
        errors.append(f"{site / name} is installed")
files = listing.read_text().splitlines()
for rel in files:
    installed = site / rel
    if not installed.is_file():
        errors.append(f"{rel} is not installed")
    elif not filecmp.cmp(root / rel, installed, shallow=False):
        errors.append(f"{rel} differs from the checkout's")
if errors:
    sys.exit("check_wheel: " + "\n  ".join(["installed package:", *errors]))
print(f"  {len(files)} data files of agents/pretrained and baselines/tuned installed, identical")
PY

step "every registered id: make, reset, 5 steps"
"$VPY" - <<'PY'
import gymnasium as gym
import numpy as np

import uav_payload_env

for env_id in uav_payload_env.ENV_IDS:
    env = gym.make(env_id)
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, reward, terminated, truncated, _ = env.step(np.zeros(env.action_space.shape, env.action_space.dtype))
        if not (np.all(np.isfinite(obs)) and np.isfinite(reward)):
            raise SystemExit(f"check_wheel: {env_id} gave a non-finite observation or reward")
        if terminated or truncated:
            break
    env.close()
    print(f"  {env_id}: ok, observation {obs.shape}")
PY

step "paper reproduction"
"$VPY" -m baselines.reproduce_paper --out "$WORK/paper" >"$WORK/paper.log" 2>&1 || {
  cat "$WORK/paper.log" >&2
  exit 1
}
for f in metrics.csv eigenvalues.csv fig2_positions.png fig3_disturbances.png run.json; do
  test -s "$WORK/paper/$f" || { echo "check_wheel: reproduce_paper wrote no $f" >&2; exit 1; }
done

if "$VPY" -c "import importlib.util, sys; sys.exit(importlib.util.find_spec('agents.benchmark') is None)"; then
  step "one benchmark episode with the shipped policies (python -m agents.benchmark)"
  "$VPY" -m agents.benchmark --out "$WORK/benchmark" --episodes 1 --scenarios paper \
    --max-episode-steps 50 --no-plots
  test -s "$WORK/benchmark/summary.csv" || { echo "check_wheel: the benchmark wrote no summary.csv" >&2; exit 1; }
  grep -qi "residual" "$WORK/benchmark/summary.csv" \
    || { echo "check_wheel: the benchmark scored no shipped residual policy" >&2; exit 1; }
else
  step "agents.benchmark not in the package yet: a shipped policy acts on one observation"
  "$VPY" - <<'PY'
from pathlib import Path

import numpy as np

import agents
from agents.policies import load_trained_policy
from agents.residual import RESIDUALS
from agents.vec_env import make_sb3_vec_env

spec = load_trained_policy(Path(agents.__file__).parent / "pretrained" / "residual_dobc_tuned")
venv = make_sb3_vec_env("UAVPayload-v0", 1, base=spec.base, env_kwargs={"max_episode_steps": 50}, **spec.residual)
action = spec.act(venv.reset())
shape = (1, RESIDUALS[spec.residual.get("residual", "torque")])
if action.shape != shape or not np.all(np.abs(action) <= 1.0):
    raise SystemExit(f"check_wheel: the shipped policy gave {action!r}, expected {shape} in [-1, 1]")
print(f"  {spec.name} from {spec.source}: action {np.round(action, 4).tolist()}")
PY
fi

step "console scripts"
"$VPY" - "$WORK/venv/bin" <<'PY'
import importlib.util
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

bin_dir = Path(sys.argv[1])
scripts = [ep for ep in entry_points(group="console_scripts") if ep.dist and ep.dist.name == "uav-payload-env"]
if not scripts:
    raise SystemExit("check_wheel: the wheel declares no console scripts")
for ep in sorted(scripts, key=lambda ep: ep.name):
    if not (bin_dir / ep.name).is_file():
        raise SystemExit(f"check_wheel: console script {ep.name} is not installed")
    if importlib.util.find_spec(ep.module) is None:
        print(f"  {ep.name}: installed; its module {ep.module} does not exist yet, not run")
        continue
    subprocess.run([str(bin_dir / ep.name), "--help"], check=True, stdout=subprocess.DEVNULL)
    print(f"  {ep.name} --help: ok")
PY

step "passed"
