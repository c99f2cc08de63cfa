"""Train a residual policy over a baseline controller, or a policy from scratch: `agents.train`.

    python train.py --base dobc --seed 0 --out runs/dobc_s0

The same command is `python -m agents.train` (or `uav-train`) from an installed package; see
`python train.py --help` and docs/training.md.
"""

import os

if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    from agents.train import main

    raise SystemExit(main())
