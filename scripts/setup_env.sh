#!/usr/bin/env bash
# Create (or reuse) the virtual environment .venv and install the project (editable) with everything
# the tests, training, benchmarks and the tuner need (extras rl, dev, tune). The CPU build of PyTorch
# is installed first so that the torch requirement of stable-baselines3 is already met and no CUDA
# build (several GB) is pulled.
#   TORCH_SPEC   torch requirement to install first (default: torch==2.13.0)
#   PYTHON       interpreter used to create the venv (default: python3)
#   VENV         location of the virtual environment (default: .venv)
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
VENV=${VENV:-.venv}
TORCH_SPEC=${TORCH_SPEC:-torch==2.13.0}
if [ ! -x "$VENV/bin/python" ]; then
  "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet --upgrade pip
if ! "$VENV/bin/python" -c "import torch" 2>/dev/null; then
  "$VENV/bin/python" -m pip install --quiet "$TORCH_SPEC"
fi
"$VENV/bin/python" -m pip install --quiet -e ".[rl,dev,tune]"
"$VENV/bin/python" -c "import uav_payload_env, torch; print('uav_payload_env', uav_payload_env.__version__, '| torch', torch.__version__)"
