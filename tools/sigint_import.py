"""How a Ctrl-C that lands during a bare `import torch` ends, counted over many tries.

    python tools/sigint_import.py [--tries 150] [--seed 0] [--code "import torch"]

Each try starts `python -c CODE` (SIGINT at its default disposition, whatever this shell ignores),
sends it SIGINT after a delay drawn uniformly from [0.05, 1.6] s (a bare `import torch` takes
1.5-2 s on the 2-core VM) and records its exit status: -2 is the normal death by an unhandled
KeyboardInterrupt, 0 that the import swallowed the signal or ended first, -6 (SIGABRT) that the
process aborted. The output of every try that did not end with -2 or 0 is printed. This is why
train.py holds signals during its imports (`agents.rundir.StopControl.deferred`).
"""

from __future__ import annotations

import argparse
import collections
import signal
import subprocess
import sys
import time

import numpy as np


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tries", type=int, default=150)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--code", default="import torch")
    args = parser.parse_args(argv)
    if args.tries <= 0:
        parser.error(f"--tries must be positive, got {args.tries}")
    delays = np.random.default_rng(args.seed).uniform(0.05, 1.6, args.tries)
    counts: collections.Counter[int] = collections.Counter()
    for i, delay in enumerate(delays):
        proc = subprocess.Popen([sys.executable, "-c", args.code], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # fmt: skip
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        output, _ = proc.communicate(timeout=120)
        counts[proc.returncode] += 1
        if proc.returncode not in (0, -signal.SIGINT):
            print(f"try {i}: SIGINT after {delay:.3f} s: exit {proc.returncode}\n{output[-1500:]}", flush=True)
    print(f"{args.code!r}, {args.tries} tries, SIGINT after U(0.05, 1.6) s, seed {args.seed}: exit status counts "
          + ", ".join(f"{code}: {n}" for code, n in sorted(counts.items())))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
