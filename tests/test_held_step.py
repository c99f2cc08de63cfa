"""The fused agent step (`agents.held_step`) against the adapter's general path.

`SB3VectorEnv(fused=True)` runs each agent step (k control steps of baseline, residual and
environment) as one compiled call; `fused=False` takes one vector-env step and two baseline calls
per control step. The two must give the same bits: observations (with the d_hat and d_hat-rate
extras), rewards with penalties, dones and every info entry, through terminations, time limits
inside a hold, an episode ending on the first control step of a hold, and the resets after them.
The general path is itself checked against plain single-env loops (tests/test_residual_interfaces.py).
"""

import numpy as np
import pytest

import agents.vec_env as vec_env
from agents.vec_env import make_sb3_vec_env


def _left_behind(venv):
    """What a step leaves in the adapter, its baseline and its vector env besides its return values."""
    ctrl, env = venv.base._controller, venv.venv
    return [ctrl.last_attitude_reference, ctrl._u, venv._u_base, env._reasons, env._errors, env.disturbances,
            env.states, env.winds, venv.base.d_hat]  # fmt: skip


def _run(fused, env_id, n, steps, seed=3, env_kwargs=None, make=None, **kwargs):
    if make is None:
        venv = make_sb3_vec_env(env_id, n, seed=seed, fused=fused, env_kwargs=env_kwargs, **kwargs)
    else:
        venv = make(fused)
    rng = np.random.default_rng(1)
    trace = {"obs": [venv.reset().copy()], "rewards": [], "dones": [], "infos": [], "state": []}
    for _ in range(steps):
        actions = rng.uniform(-1, 1, (n, venv.action_space.shape[0])).astype(np.float32)
        obs, rewards, dones, infos = venv.step(actions)
        trace["obs"].append(obs.copy())
        trace["rewards"].append(rewards.copy())
        trace["dones"].append(dones.copy())
        trace["infos"].append(infos)
        trace["state"].append([np.array(x, copy=True) for x in _left_behind(venv)])
    venv.close()
    return trace


def _assert_same(a, b):
    for step, (left_a, left_b) in enumerate(zip(a["state"], b["state"], strict=True)):
        for k, (x, y) in enumerate(zip(left_a, left_b, strict=True)):
            np.testing.assert_array_equal(x, y, err_msg=f"agent step {step}, item {k} of _left_behind")
    np.testing.assert_array_equal(np.array(a["obs"]), np.array(b["obs"]))
    np.testing.assert_array_equal(np.array(a["rewards"]), np.array(b["rewards"]))
    np.testing.assert_array_equal(np.array(a["dones"]), np.array(b["dones"]))
    for infos_a, infos_b in zip(a["infos"], b["infos"], strict=True):
        for x, y in zip(infos_a, infos_b, strict=True):
            assert set(x) == set(y)
            for key, value in x.items():
                if key == "terminal_observation":
                    np.testing.assert_array_equal(value, y[key])
                elif key == "episode":
                    assert (value["r"], value["l"]) == (y[key]["r"], y[key]["l"])
                else:
                    assert value == y[key], key


def _ends(trace):
    """(terminations, time limits) over the run."""
    infos = [info for step in trace["infos"] for info in step if info]
    failed = sum(info["failed"] == 1.0 for info in infos)
    return failed, len(infos) - failed


CASES = {
    # The shipped configuration (train.py's defaults) over randomized parameters and winds
    # (random constant + gusts + Dryden: the wind of the hold is sampled in one block).
    "setpoint-dobc-tuned": dict(
        env_id="UAVPayloadRandomized-v0", base="dobc-tuned", residual="setpoint", action_repeat=5,
        include_d_hat=True, include_d_hat_rate=True, env_kwargs={"max_episode_steps": 21},
    ),
    # Large torque residuals: terminations inside and at the start of holds.
    "torque-crashes": dict(
        env_id="UAVPayload-v0", base="dobc-tuned", residual="torque", action_repeat=4, residual_scale=1.0,
        include_d_hat=True, include_d_hat_rate=True,
    ),
    "accel-reference-penalties": dict(
        env_id="UAVPayloadTurbulence-v0", base="reference-tuned", residual="accel", action_repeat=3,
        accel_scale=10.0, include_d_hat_rate=True, residual_penalty=0.3, residual_rate_penalty=0.1,
        env_kwargs={"max_episode_steps": 40},
    ),
    "torque-dobc-every-step": dict(
        env_id="UAVPayloadRandomized-v0", base="dobc", residual="torque", action_repeat=1, include_d_hat=True,
        env_kwargs={"max_episode_steps": 30},
    ),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(CASES))
def test_fused_step_equals_the_general_path(case):
    kwargs = CASES[case]
    fused = _run(True, n=4, steps=60, **kwargs)
    general = _run(False, n=4, steps=60, **kwargs)
    _assert_same(fused, general)
    failed, limits = _ends(fused)
    assert failed + limits > 0  # every case crosses episode ends
    if case == "torque-crashes":
        assert failed > 0


def test_episode_ending_on_the_first_control_step_of_a_hold():
    """21 control steps with holds of 5: the time limit falls on the first step of the fifth hold,
    where the terminal observation's extras are those of the agent's last observation."""
    kwargs = dict(CASES["setpoint-dobc-tuned"])
    fused = _run(True, n=2, steps=6, **kwargs)
    general = _run(False, n=2, steps=6, **kwargs)
    _assert_same(fused, general)
    assert fused["dones"][4].all() and not np.array(fused["dones"][:4]).any()
    assert all(info["episode"]["l"] == 21 for info in fused["infos"][4])


def test_shipped_configuration_takes_the_fused_path(monkeypatch):
    """The speed of training rests on it: the general path must not run in train.py's setting."""

    def general(self):
        raise AssertionError("general path taken")

    monkeypatch.setattr(vec_env.SB3VectorEnv, "_step_general", general)
    _run(True, n=2, steps=3, **CASES["setpoint-dobc-tuned"])


def test_general_path_where_the_fused_step_does_not_apply(monkeypatch):
    """The oracle (its disturbance comes from outside) and the base-action extra run the general path."""
    calls = []
    original = vec_env.SB3VectorEnv._step_general

    def general(self):
        calls.append(1)
        return original(self)

    monkeypatch.setattr(vec_env.SB3VectorEnv, "_step_general", general)
    _run(True, "UAVPayload-v0", 2, 2, base="dobc-oracle", residual="setpoint")
    _run(True, "UAVPayload-v0", 2, 2, base="dobc-tuned", residual="torque", include_base_action=True)
    assert len(calls) == 4


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_actions_are_refused_before_any_step(bad):
    """Refused before anything moves: the states, the winds and the Dryden noise (its cursors and
    every row's generator) are as before, and the next finite step is the one a fresh copy takes."""
    made = [
        make_sb3_vec_env("UAVPayloadRandomized-v0", 2, base="dobc-tuned", seed=0, residual="setpoint", action_repeat=5)
        for _ in range(2)
    ]
    for venv in made:
        venv.reset()
    venv, twin = made
    dryden = venv.venv._wind_sampler.fused._parts[2]  # the Dryden part of the fused winds
    before = (venv.venv.states.copy(), venv.venv.winds.copy(), dryden.cursor.copy(),
              [rng.bit_generator.state for rng in dryden.noise_rngs])  # fmt: skip
    actions = np.zeros((2, 6), dtype=np.float32)
    actions[1, 2] = bad
    with pytest.raises(ValueError, match=r"rows \[1\]"):
        venv.step(actions)
    np.testing.assert_array_equal(venv.venv.states, before[0])
    np.testing.assert_array_equal(venv.venv.winds, before[1])
    np.testing.assert_array_equal(dryden.cursor, before[2])
    assert [rng.bit_generator.state for rng in dryden.noise_rngs] == before[3]
    actions[1, 2] = 0.5
    for _ in range(60):  # past a noise refill (a block of 1,000 steps, 25 a step)
        got, want = venv.step(actions), twin.step(actions)
        for a, b in zip(got[:3], want[:3], strict=True):
            np.testing.assert_array_equal(a, b)


def test_a_non_finite_baseline_command_stops_the_step_with_its_rows():
    """A command that is not finite (here a NaN planted in row 1's disturbance estimate) is never
    applied: the fused step stops that row before its environment steps and names the row."""
    venv = make_sb3_vec_env("UAVPayload-v0", 2, base="dobc-tuned", seed=0, residual="setpoint", action_repeat=5)
    venv.reset()
    venv.base.kernel_arrays()[25][1, 0] = np.nan  # the D the control law reads (BaselinePolicy.kernel_arrays)
    state = venv.venv.states[1].copy()
    with pytest.raises(ValueError, match=r"baseline's command is not finite in rows \[1\]"):
        venv.step(np.zeros((2, 6), dtype=np.float32))
    np.testing.assert_array_equal(venv.venv.states[1], state)


def test_torque_residual_with_baseline_limits_other_than_the_environments():
    """The torque residual is combined and saturated with the environment's limits on both paths,
    while the baseline computes its command with its own."""
    from agents.vec_env import SB3VectorEnv
    from baselines.policy import BaselinePolicy
    from uav_payload_env.actuators import ActuatorLimits
    from uav_payload_env.vector_env import UAVPayloadVectorEnv

    def make(fused):
        env = UAVPayloadVectorEnv(num_envs=3, max_episode_steps=30)
        env.reset(seed=0)
        base = BaselinePolicy("dobc-tuned", env, limits=ActuatorLimits(thrust_max=38.4))
        return SB3VectorEnv(env, base=base, residual="torque", residual_scale=0.5, action_repeat=4, fused=fused)

    fused, general = _run(True, None, 3, 25, make=make), _run(False, None, 3, 25, make=make)
    _assert_same(fused, general)


def test_a_step_that_stopped_part_way_must_be_reset_first():
    venv = make_sb3_vec_env("UAVPayload-v0", 2, base="dobc-tuned", seed=0, residual="setpoint", action_repeat=5)
    venv.reset()
    for _ in range(3):
        venv.step(np.zeros((2, 6), dtype=np.float32))
    venv.base.kernel_arrays()[25][1, 0] = np.nan
    with pytest.raises(ValueError, match="stopped part-way"):
        venv.step(np.zeros((2, 6), dtype=np.float32))
    with pytest.raises(RuntimeError, match=r"call reset\(\) before stepping again"):
        venv.step(np.zeros((2, 6), dtype=np.float32))
    venv.reset()
    obs, _, _, _ = venv.step(np.zeros((2, 6), dtype=np.float32))
    assert np.isfinite(obs).all()
