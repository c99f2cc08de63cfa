"""Score the baselines and the learned residual policies on the same episodes: `agents.benchmark`.

    python benchmark.py --out results/benchmark

The same command is `python -m agents.benchmark` (or `uav-benchmark`) from an installed package;
see `python benchmark.py --help`.
"""

import os

if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    from agents.benchmark import main

    raise SystemExit(main())
