"""The benchmark's scenarios and the seed ranges that keep training, selection and testing apart.

    from uav_payload_env.scenarios import SCENARIOS, BENCH_SEED_BASE
    env = gymnasium.make_vec(SCENARIOS["gusts"].env_id, num_envs=20, **SCENARIOS["gusts"].kwargs)

Each scenario is a registered id (`uav_payload_env.registration.ENV_IDS`) with keyword arguments
for `gymnasium.make`; durations come from the registered time limits. Every registered id is a
scenario as registered (`paper`, `hover`, `figure_eight`, `turbulence`, `training_distribution`),
and four more vary the paper's mission (stronger wind, gusts, an off-nominal payload) and the
figure-eight (turbulence). Seed ranges (disjoint):
training environments draw their seeds from [TRAIN_SEED_BASE, 2**32), train.py's model selection
uses EVAL_SEED_BASE + i, the benchmark BENCH_SEED_BASE + i, and the gain tuner TUNE_SEED_BASE + i.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType

__all__ = ["BENCH_SEED_BASE", "EVAL_SEED_BASE", "SCENARIOS", "TRAIN_SEED_BASE", "TUNE_SEED_BASE", "Scenario"]

EVAL_SEED_BASE = 1_000_000
BENCH_SEED_BASE = 2_000_000
TUNE_SEED_BASE = 3_000_000
TRAIN_SEED_BASE = 2**31


@dataclass(frozen=True)
class Scenario:
    """A benchmark scenario: `gymnasium.make(env_id, **kwargs)`; `description` is for the tables."""

    env_id: str
    kwargs: dict = field(default_factory=dict)
    description: str = ""

    def to_dict(self) -> dict:
        return {"env_id": self.env_id, "kwargs": self.kwargs, "description": self.description}


SCENARIOS: MappingProxyType[str, Scenario] = MappingProxyType(
    {
        "paper": Scenario("UAVPayload-v0", {}, "the paper's mission and constant wind (2, 1, 0) m/s"),
        "strong_wind": Scenario(
            "UAVPayload-v0",
            {"wind": {"type": "random_constant", "speed_range": [4.0, 6.0]}},
            "paper mission, constant wind of 4-6 m/s from a random direction",
        ),
        "gusts": Scenario(
            "UAVPayload-v0",
            {
                "wind": {
                    "type": "sum",
                    "components": ["paper", {"type": "discrete_gust", "amplitude_range": [2.0, 4.0], "n_gusts": 2}],
                }
            },
            "paper mission and wind plus two 1-cosine gusts of 2-4 m/s",
        ),
        "turbulence": Scenario(
            "UAVPayloadTurbulence-v0", {}, "paper mission, paper mean wind plus light Dryden turbulence"
        ),
        "payload_off_nominal": Scenario(
            "UAVPayload-v0",
            {"randomize": {"m_p": [0.6, 0.8], "l": [1.0, 1.5], "m": None, "C_d_v": None, "C_d_p": None}},
            "paper mission and wind, payload 0.6-0.8 kg (nominal 0.4) on a 1-1.5 m rod (nominal 2)",
        ),
        "figure_eight_turbulence": Scenario(
            "UAVPayloadFigureEight-v0",
            {"wind": "paper_plus_dryden"},
            "figure-eight tracking in the paper's wind plus light Dryden turbulence",
        ),
        "hover": Scenario(
            "UAVPayloadHover-v0", {}, "hold position in a random constant wind of 0-8 m/s plus a 1-cosine gust"
        ),
        "figure_eight": Scenario("UAVPayloadFigureEight-v0", {}, "figure-eight tracking in the paper's wind"),
        "training_distribution": Scenario(
            "UAVPayloadRandomized-v0",
            {},
            "the residuals' training task: random wind, gusts, turbulence, randomized payload, rod, masses",
        ),
    }
)
