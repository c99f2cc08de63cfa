"""The winds sampled inside the compiled steps (`wind.fused`): the bits of each model's
own `sample`, which the vector env's single-env equality rests on."""

import gymnasium as gym
import numpy as np
import pytest
from kernel_adapters import wind_substeps_row_arrays as wind_substeps_row

import uav_payload_env  # noqa: F401
from uav_payload_env.wind.batched import BatchedWindSampler
from uav_payload_env.wind.fused import PART_DRYDEN, PART_GUST, PART_STEADY, FusedWind
from uav_payload_env.wind.models import make_wind

_GUSTS = {"type": "discrete_gust", "n_gusts": 3, "onset_range": [0.0, 0.05], "duration_range": [0.02, 0.1]}
_FUSED_SPECS = {
    "gusts": (_GUSTS, [PART_GUST]),
    "dryden": ("dryden_light", [PART_DRYDEN]),
    "dryden_with_mean": ("paper_plus_dryden", [PART_DRYDEN]),
    "random_constant": ("random_constant", [PART_STEADY]),  # time-invariant: fused only if asked
    "steady_gust": ({"type": "sum", "components": ["random_constant", _GUSTS]}, [PART_STEADY, PART_GUST]),
    "dryden_gust_steady": (
        {"type": "sum", "components": ["dryden_light", _GUSTS, "paper"]},
        [PART_DRYDEN, PART_GUST, PART_STEADY],
    ),
}


def _models(spec, n, dt, noise_block=None):
    """N pairs of models reset alike (one for the sampler, one sampled on its own), the sampler's
    model sampled at step 0 before `refresh`, as the vector env's reset does; noise_block: the
    Dryden batch's noise block made that short."""
    batched, own = [make_wind(spec) for _ in range(n)], [make_wind(spec) for _ in range(n)]
    sampler = BatchedWindSampler(batched)
    if noise_block is not None:
        sampler.fused._parts[PART_DRYDEN].noise = np.zeros((n, noise_block, 5))
    winds = np.empty((n, 2, 3))
    for i in range(n):
        batched[i].reset(np.random.default_rng(i), dt)
        own[i].reset(np.random.default_rng(i), dt)
        winds[i] = batched[i].sample(0.0, np.zeros((2, 3)))
        sampler.refresh(i, batched[i])
    return sampler, own, winds


@pytest.mark.parametrize(
    "name, n_sub, noise_block",
    [(name, 7, None) for name in sorted(_FUSED_SPECS)] + [("dryden", 11, 8), ("dryden_gust_steady", 11, 8)],
)
def test_fused_winds_are_the_bits_of_each_models_sample(name, n_sub, noise_block):
    """Control steps of 7 substeps from every row, some rows skipped now and then, over more steps
    than a Dryden noise block (refills at odd places); with a block of 8, the sixth call takes
    n_sub = 11 steps (the block grows, and `arrays` must hand over the new one). W and the end
    wind equal each model's own sample at those steps, to the bit."""
    spec, order = _FUSED_SPECS[name]
    dt, n = 0.002, 3
    sampler, own, winds = _models(spec, n, dt, noise_block)
    fused = sampler.fused
    assert fused is not None and fused._order.tolist() == order
    points = np.zeros((2, 3))
    W = np.empty((n, n_sub, 2, 3))
    part, new, total = np.empty((1, n_sub, 3)), np.empty(5), np.empty((n_sub, 3))
    steps = np.zeros(n, dtype=np.int64)
    block = sampler._batch.noise.shape[1] if order == [PART_DRYDEN] else 100
    if noise_block is not None:
        assert PART_DRYDEN in order and fused._parts[PART_DRYDEN].noise.shape[1] == noise_block
    last = [model.sample(0.0, points) for model in own]  # each model's wind at its current step
    for call in range(max(2 * block // 7 + 3, 12)):
        m = n_sub if call == 5 else 7  # substeps in this call
        rows = np.arange(n) if call % 4 else np.array([0, 2])
        fused.prepare(rows, m)
        arrays = fused.arrays()
        for i in rows:
            wind_substeps_row(i, steps[i], m, W, winds, *arrays, part, new, total)
            expected = [last[i]] + [own[i].sample((steps[i] + s) * dt, points) for s in range(1, m + 1)]
            assert W[i, :m].tobytes() == np.array(expected[:m]).tobytes(), (call, i)
            assert winds[i].tobytes() == expected[m].tobytes(), (call, i)
            last[i] = expected[m]
        steps[rows] += m
    if noise_block is not None:
        assert fused._parts[PART_DRYDEN].noise.shape[1] == n_sub  # grown once


@pytest.mark.parametrize(
    "spec",
    [
        {"type": "sum", "components": ["gusts", "gusts"]},  # one part of a kind at most
        {"type": "sum", "components": ["random_constant", {"type": "sum", "components": ["gusts", "dryden_light"]}]},
    ],
    ids=["repeated_kind", "nested_sum"],
)
def test_structures_it_does_not_know_are_left_to_the_sampler(spec):
    """A sum with a repeated kind, or a nested sum (a + (b + c) is not (a + b) + c in floating
    point), has no fused view; the vector env then samples those rows in Python, with the same
    bits as the single env."""
    assert BatchedWindSampler([make_wind(spec)]).fused is None
    venv = gym.make_vec("UAVPayload-v0", num_envs=2, vectorization_mode="vector_entry_point", wind=spec)
    single = gym.make("UAVPayload-v0", wind=spec)
    venv.reset(seed=3)
    single.reset(seed=4)
    assert not venv.unwrapped._fused.any()
    hover = np.tile(venv.unwrapped.hover_action, (2, 1)).astype(np.float32)
    for _ in range(30):
        obs, _, _, _, infos = venv.step(hover)
        s_obs, _, _, _, s_info = single.step(hover[1])
        assert obs[1].tobytes() == s_obs.tobytes() and infos["wind"][1].tobytes() == s_info["wind"].tobytes()


@pytest.mark.parametrize("env_id", ["UAVPayloadHover-v0", "UAVPayloadTurbulence-v0"])
def test_the_registered_time_varying_winds_are_fused(env_id):
    """The gust and Dryden scenarios run with their wind sampled in the compiled step (the
    equality with the single env is tests/test_vector_env.py's)."""
    venv = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    assert venv.unwrapped._fused.all()
    assert FusedWind.of(venv.unwrapped._wind_sampler._batch) is not None
