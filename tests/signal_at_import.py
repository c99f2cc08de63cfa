"""Run a script of the checkout and send this process SIGINT at the moment a given module starts to
import.

    python tests/signal_at_import.py MODULE SCRIPT ARGS...    # SCRIPT: train.py, benchmark.py

Used by tests/test_signals.py: a Ctrl-C that lands inside an import of a native library, every time,
instead of at whatever a sleep happens to hit. At exit it prints one line per watched library:
`imported NAME: True` when the library ended up fully imported, `False` when its import was cut off.
"""

import atexit
import importlib.abc
import os
import runpy
import signal
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WATCHED = ("numba", "torch", "stable_baselines3", "torch._dynamo")


class SignalAtImport(importlib.abc.MetaPathFinder):
    def __init__(self, name: str) -> None:
        self.name = name
        self.sent = False

    def find_spec(self, fullname, path, target=None):
        if fullname == self.name and not self.sent:
            self.sent = True
            print(f"sending SIGINT while importing {fullname}", flush=True)
            os.kill(os.getpid(), signal.SIGINT)
        return None  # the normal finders import it


def report() -> None:
    for name in WATCHED:
        module = sys.modules.get(name)  # an import that raised leaves no entry behind
        complete = module is not None
        if name == "torch" and complete:
            complete = hasattr(module, "nn") and hasattr(module.nn, "Linear")
        print(f"imported {name}: {complete}", flush=True)


if __name__ == "__main__":
    target, script, *script_args = sys.argv[1:]
    sys.path.insert(0, str(ROOT))
    sys.meta_path.insert(0, SignalAtImport(target))
    atexit.register(report)
    sys.argv = [str(ROOT / script), *script_args]
    runpy.run_path(str(ROOT / script), run_name="__main__")
