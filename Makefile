# Convenience targets, each a command of the README; `reproduce` and `bench` write under results/
# and replace what an earlier `make` left there (--overwrite); `train` refuses an existing run.
PY := .venv/bin/python

.PHONY: setup test test-all lint check-wheel reproduce bench benchmark train clean-numba-cache

setup:
	bash scripts/setup_env.sh

test: setup
	$(PY) -m pytest -m "not slow" -q

test-all: setup
	$(PY) -m pytest -q

lint: setup
	.venv/bin/ruff check . && .venv/bin/ruff format --check .

# The wheel installed in a clean venv outside the checkout, smoke-tested from another directory.
check-wheel:
	bash scripts/check_wheel.sh

reproduce: setup
	$(PY) -m baselines.reproduce_paper --out results/paper --overwrite

bench: setup
	$(PY) -m agents.bench --out results/bench.json --overwrite

benchmark: setup
	$(PY) benchmark.py --out results/benchmark

train: setup
	$(PY) train.py --seed 0 --out runs/my_residual

# numba's on-disk cache does not see edits to the functions a kernel inlines from other modules
# (e.g. wind/fused.py, wind/gust.py and wind/dryden.py inside kernels/vector_step.py and agents/held_step.py):
# clear it after editing a compiled function (README "Documentation").
clean-numba-cache:
	find . -path ./.venv -prune -o \( -name "*.nbi" -o -name "*.nbc" \) -print -exec rm -f {} +
