import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hypothesis import settings  # noqa: E402

# The default suite gates CI, so its property-based examples are the same on every run
# (derandomized); `pytest --hypothesis-profile=explore` draws fresh random examples to hunt for
# new failures (one found this way: docs/robustness.md, row 25).
settings.register_profile("deterministic", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile("deterministic")
