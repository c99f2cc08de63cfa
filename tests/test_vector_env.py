"""The native vector env: Gymnasium conformance, equality with N single envs, SB3 adapter, PPO."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import uav_payload_env  # noqa: F401
from uav_payload_env.vector_env import UAVPayloadVectorEnv


def make_vec(env_id="UAVPayloadRandomized-v0", n=4, **kwargs):
    return gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)


def test_make_vec_returns_the_native_vector_env():
    envs = make_vec()
    assert isinstance(envs.unwrapped, UAVPayloadVectorEnv)
    assert envs.observation_space.shape == (4, 36) and envs.action_space.shape == (4, 4)
    assert envs.unwrapped.max_episode_steps == 2000  # the registered time limit


@pytest.mark.parametrize("env_id", ["UAVPayloadRandomized-v0", "UAVPayloadTurbulence-v0", "UAVPayloadHover-v0"])
def test_same_trajectories_as_single_envs_bit_for_bit(env_id):
    """Env i of the vector env seeded s equals a single env seeded s + i, including autoresets
    (NEXT_STEP: the step after an episode ends resets it, with reward 0)."""
    n, seed = 3, 21
    venv = make_vec(env_id, n, max_episode_steps=150)
    singles = [gym.make(env_id, max_episode_steps=150) for _ in range(n)]
    obs, _ = venv.reset(seed=seed)
    for i, env in enumerate(singles):
        np.testing.assert_array_equal(env.reset(seed=seed + i)[0], obs[i])
    rng = np.random.default_rng(0)
    hover = venv.unwrapped.hover_action
    done = [False] * n
    ends = 0
    for _ in range(400):
        actions = (hover + rng.uniform(-0.3, 0.3, (n, 4))).astype(np.float32)
        obs, rewards, term, trunc, infos = venv.step(actions)
        for i, env in enumerate(singles):
            if done[i]:
                o, r = env.reset()[0], 0.0
                done[i] = False
            else:
                o, r, te, tr, info = env.step(actions[i])
                assert (te, tr) == (term[i], trunc[i])
                np.testing.assert_array_equal(info["state"], infos["state"][i])
                done[i] = te or tr
                ends += done[i]
            np.testing.assert_array_equal(o, obs[i])
            assert r == rewards[i]
    assert ends >= 3  # autoresets were exercised


def test_gymnasium_vector_checks():
    from gymnasium.utils.env_checker import data_equivalence

    envs = make_vec(n=2)
    obs1, info1 = envs.reset(seed=5)
    obs2, info2 = envs.reset(seed=5)
    assert data_equivalence(obs1, obs2)
    assert envs.observation_space.contains(obs1)
    actions = envs.action_space.sample()
    obs, rewards, term, trunc, infos = envs.step(actions)
    assert envs.observation_space.contains(obs)
    assert rewards.shape == (2,) and rewards.dtype == np.float64
    assert term.dtype == bool and trunc.dtype == bool
    assert infos["state"].shape == (2, 16) and infos["_state"].all()


def test_same_step_autoreset_returns_final_observation():
    envs = UAVPayloadVectorEnv(num_envs=2, max_episode_steps=5, autoreset_mode="same_step")
    assert envs.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    envs.reset(seed=0)
    hover = np.tile(envs.hover_action, (2, 1))
    for _ in range(4):
        _, _, _, trunc, infos = envs.step(hover)
        assert not trunc.any()
    obs, _, _, trunc, infos = envs.step(hover)
    assert trunc.all() and infos["_final_obs"].all()
    assert infos["final_info"]["episode_time"][0] == pytest.approx(0.05)
    np.testing.assert_array_equal(envs.states[:, 8:], 0.0)  # reset at once, at rest
    assert not np.array_equal(obs, infos["final_obs"])


def _flat(infos: dict, prefix: str = "") -> dict:
    """infos as {dotted key: array}, the object arrays of final_obs stacked (sync: None rows)."""
    flat = {}
    for key, value in infos.items():
        if isinstance(value, dict):
            flat.update(_flat(value, f"{prefix}{key}."))
        else:
            flat[prefix + key] = np.asarray(value)
    return flat


@pytest.mark.parametrize("mode", ["same_step", "next_step"])
def test_infos_have_the_keys_shapes_and_values_of_gymnasiums_sync_env(mode):
    """The native env's infos against `gym.make_vec(..., "sync")` with TrackingMetrics, at every
    step of episodes that end one row at a time and all together: the same keys, masks and shapes
    (reward_terms a dict of arrays, as the single env's dict becomes; it was an (N, 4) array), the
    same values (the episode metrics to round-off: other summation order). In SAME_STEP the top-level
    infos of a row that ended describe its new episode, as its observation does; they described the
    ended one, and held its episode metrics, which belong in final_info only. final_obs is the one
    documented difference (an (N, 36) array, zero where sync has None)."""
    from uav_payload_env.metrics import EPISODE_METRIC_KEYS
    from uav_payload_env.wrappers import TrackingMetrics

    auto = AutoresetMode.SAME_STEP if mode == "same_step" else AutoresetMode.NEXT_STEP
    sync = gym.make_vec("UAVPayloadRandomized-v0", num_envs=3, vectorization_mode="sync", max_episode_steps=60,
                        wrappers=[TrackingMetrics], vector_kwargs={"autoreset_mode": auto})  # fmt: skip
    native = gym.make_vec("UAVPayloadRandomized-v0", num_envs=3, vectorization_mode="vector_entry_point",
                          max_episode_steps=60, autoreset_mode=mode)  # fmt: skip
    sync.reset(seed=5)
    native.reset(seed=5)
    rng = np.random.default_rng(0)
    ends = []
    for _ in range(70):
        actions = (rng.uniform(-0.1, 0.1, (3, 4)) - [0.03, 0, 0, 0]).astype(np.float32)
        actions[0, 1] = 1.0  # row 0 tips over every ~21 steps; rows 1 and 2 are truncated at 60
        expected, got = sync.step(actions), native.step(actions)
        for a, b in zip(expected[:4], got[:4], strict=True):
            np.testing.assert_array_equal(a, b)
        ends.append(int((expected[2] | expected[3]).sum()))
        want, have = _flat(expected[4]), _flat(got[4])
        assert set(have) == set(want)
        for key, value in want.items():
            if key == "final_obs":  # sync: an object array, None where the row did not end
                mask = want["_final_obs"]
                np.testing.assert_array_equal(np.stack(list(value[mask])), have[key][mask])
                continue
            assert have[key].shape == value.shape, key
            parent, _, name = key.rpartition(".")
            mask = want[f"{parent}._{name}" if parent else f"_{name}"] if not name.startswith("_") else True
            if not name.startswith("_"):  # the rows without the key: zero in both ("" and None in strings)
                assert not np.any(have[key][~mask].astype(bool)) and not np.any(value[~mask].astype(bool)), key
            if name in EPISODE_METRIC_KEYS and value.dtype != bool:
                np.testing.assert_allclose(have[key][mask], value[mask], rtol=1e-12, atol=1e-15, err_msg=key)
            else:
                np.testing.assert_array_equal(have[key][mask], value[mask], err_msg=key)
    assert sorted(set(ends)) == [0, 1, 2]  # steps where one row ends, and where two do
    if mode == "same_step":  # the top-level infos never hold an ended episode's metrics
        assert "iae" not in got[4] and "iae" in got[4].get("final_info", {"iae": 0})
    sync.close()
    native.close()


def test_episode_metrics_equal_offline_metrics():
    from uav_payload_env.metrics import tracking_metrics

    envs = UAVPayloadVectorEnv(num_envs=2, max_episode_steps=120)
    envs.reset(seed=1)
    times, errors = [[0.0], [0.0]], [[envs.references[i, 0] - envs.states[i, :3]] for i in range(2)]
    actions = np.tile(envs.hover_action, (2, 1)) + 0.01
    for _ in range(120):
        _, _, term, trunc, infos = envs.step(actions)
        for i in range(2):
            times[i].append(infos["time"][i])
            errors[i].append(infos["reference"][i, 0] - infos["state"][i, :3])
    assert trunc.all()
    for i in range(2):
        offline = tracking_metrics(np.array(times[i]), np.array(errors[i]))
        for key, value in offline.items():
            assert infos[key][i] == pytest.approx(value, rel=1e-12)


def test_bad_actions_and_arguments():
    envs = UAVPayloadVectorEnv(num_envs=2)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        envs.step(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="finite"):
        envs.step(np.array([[0, 0, 0, 0], [np.nan, 0, 0, 0]]))
    with pytest.raises(ValueError, match="num_envs"):
        UAVPayloadVectorEnv(num_envs=0)
    with pytest.raises(ValueError, match="seed"):
        envs.reset(seed=[1, 2, 3])


def test_sb3_adapter_residual_zero_equals_baseline_and_ppo_trains():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.evaluation import evaluate_episodes
    from agents.vec_env import make_sb3_vec_env
    from baselines.policy import BaselinePolicy

    # Zero residual through the batched adapter == the DOBC policy on single envs.
    venv = make_sb3_vec_env("UAVPayload-v0", 2, base="dobc", env_kwargs={"max_episode_steps": 200})
    episodes = evaluate_episodes(venv, lambda o: np.zeros((o.shape[0], 4), np.float32), [3, 4])
    for seed, episode in zip([3, 4], episodes, strict=True):
        from uav_payload_env.wrappers import TrackingMetrics

        env = TrackingMetrics(gym.make("UAVPayload-v0", max_episode_steps=200))
        policy = BaselinePolicy("dobc", env)
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            action, _ = policy.predict(obs)
            obs, _, term, trunc, info = env.step(action)
            done = term or trunc
        assert episode["iae"] == pytest.approx(info["iae"], rel=1e-9)
    # A few hundred PPO steps on the adapter, with episodes cut at 50 steps: PPO's episode record
    # (filled from the adapter's info["episode"]) holds every env's episode, none longer than the
    # limit, with a finite return.
    venv = make_sb3_vec_env("UAVPayloadRandomized-v0", 4, base="dobc", seed=0, env_kwargs={"max_episode_steps": 50})
    model = PPO(
        "MlpPolicy",
        VecNormalize(venv),
        n_steps=64,
        batch_size=64,
        n_epochs=1,
        policy_kwargs={"net_arch": [8]},
    )
    model.learn(256)
    lengths = [episode["l"] for episode in model.ep_info_buffer]
    assert len(lengths) >= 4 and all(1 <= length <= 50 for length in lengths), lengths
    assert all(np.isfinite(episode["r"]) for episode in model.ep_info_buffer)


def _rollout(env_id: str, general_only: bool, monkeypatch) -> tuple[list, int]:
    """Observations, rewards, flags and info arrays of 3 envs over 260 random steps (episodes of
    100 steps, so autoresets happen), and how many steps took the one-call path."""
    calls = {"common": 0}
    common = UAVPayloadVectorEnv._advance_common

    def counted(self, *args):
        calls["common"] += 1
        return common(self, *args)

    with monkeypatch.context() as patch:
        patch.setattr(UAVPayloadVectorEnv, "_advance_common", counted)
        if general_only:
            patch.setattr(UAVPayloadVectorEnv, "_common_case", lambda self, *args: False)
        venv = make_vec(env_id, 3, max_episode_steps=100)
        out = [venv.reset(seed=5)[0]]
        rng = np.random.default_rng(1)
        hover = venv.unwrapped.hover_action
        for _ in range(260):
            obs, rewards, term, trunc, infos = venv.step(hover + rng.uniform(-0.3, 0.3, (3, 4)))
            out += [obs, rewards, term, trunc]
            for key in sorted(infos):  # reward_terms: a dict of arrays and masks
                values = [infos[key][k] for k in sorted(infos[key])] if isinstance(infos[key], dict) else [infos[key]]
                out += [value for value in values if value.dtype != object]
    return out, calls["common"]


@pytest.mark.parametrize(
    "env_id",
    [
        "UAVPayload-v0",  # constant wind
        "UAVPayloadHover-v0",  # random-constant wind plus a gust
        "UAVPayloadTurbulence-v0",  # Dryden turbulence
    ],
)
def test_one_call_step_equals_the_general_path_bit_for_bit(env_id, monkeypatch):
    """The compiled one-call step (`kernels.vector_step`) gives the bits of the general NumPy path."""
    fast, n_common = _rollout(env_id, False, monkeypatch)
    general, n_general_common = _rollout(env_id, True, monkeypatch)
    assert n_general_common == 0 and n_common == 260  # the steps with resets too (those rows skipped)
    assert len(fast) == len(general)
    for a, b in zip(fast, general, strict=True):
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes()


def test_episode_end_messages_are_the_reasons_text():
    """infos["termination_message"]: the ended rows' str(termination_reason), "" elsewhere (built
    from the codes, not from each row's enum)."""
    venv = make_vec("UAVPayload-v0", 4, max_episode_steps=60)
    venv.reset(seed=2)
    rng = np.random.default_rng(3)
    seen = set()
    for _ in range(200):
        _, _, term, trunc, infos = venv.step(rng.uniform(-1, 1, (4, 4)).astype(np.float32))
        done = term | trunc
        if done.any():
            expected = [str(r) if d else "" for r, d in zip(infos["termination_reason"], done, strict=True)]
            assert infos["termination_message"].tolist() == expected
            # and the dtype str() of every row's reason gives (the width of the longest of them)
            assert infos["termination_message"].dtype == infos["termination_reason"].astype(str).dtype
            seen |= {str(r) for r in infos["termination_reason"][done]}
    assert len(seen) >= 2, seen  # a failure and a time limit at least


def test_step_infos_are_the_callers_own_arrays():
    """Every info array and mask of a step is its own: writing into one (a caller's
    bookkeeping) changes no other key, no later step's infos and not the environment (the masks
    are rows of one block, the reasons a copy of one all-NONE array)."""
    venv = make_vec("UAVPayload-v0", 3)
    venv.reset(seed=0)
    hover = np.tile(venv.unwrapped.hover_action, (3, 1))
    _, _, _, _, first = venv.step(hover)
    assert set(first["termination_reason"]) == {first["termination_reason"][0]}
    for name, value in list(first.pop("reward_terms").items()):  # its arrays and masks, as the others
        first[f"reward_terms.{name}"] = value
    keys = [key for key in first if isinstance(first[key], np.ndarray)]
    for key in keys:
        if first[key].dtype == bool:
            first[key][:] = False
        elif first[key].dtype == object:
            first[key][:] = None
        else:
            first[key][...] = -7
    _, _, _, _, second = venv.step(hover)
    for name, value in list(second.pop("reward_terms").items()):
        second[f"reward_terms.{name}"] = value
    for key in keys:
        if key.startswith("_") or key.startswith("reward_terms._"):
            assert second[key].all(), key
        elif second[key].dtype == object:
            assert not any(reason is None for reason in second[key]), key
        else:
            assert not np.any(second[key] == -7), key
    masks = [key for key in second if key.startswith("_")]
    second[masks[0]][:] = False
    assert all(second[key].all() for key in masks[1:])


def _first_truncations(envs, steps: int) -> list[int]:
    """The step at which each row's first episode is truncated, under hover actions."""
    hover_action = gym.make("UAVPayloadHover-v0").unwrapped.hover_action  # the same in every mode
    hover = np.tile(hover_action, (envs.num_envs, 1)).astype(np.float32)
    first = [0] * envs.num_envs
    for n in range(1, steps + 1):
        _, _, terminated, truncated, _ = envs.step(hover)
        assert not terminated.any()
        for i in np.flatnonzero(truncated):
            first[i] = first[i] or n
        if all(first):
            return first
    return first


@pytest.mark.parametrize("mode", ["sync", "vector_entry_point"])
def test_time_limits_follow_each_episodes_mission_in_both_vector_modes(mode):
    """One rule in both modes (as gym.make): the end of the episode's own mission, or an integer
    max_episode_steps if that comes first; never past the mission."""
    kwargs = {"ctrl_dt": 0.1, "wind": "none", "vectorization_mode": mode}
    for cap, trajectory, expected in ((150, None, 100), (150, 30.0, 150), (None, 30.0, 300), (150, 3.0, 30)):
        extra = {} if cap is None else {"max_episode_steps": cap}
        envs = gym.make_vec("UAVPayloadHover-v0", num_envs=2, **kwargs, **extra)  # a 10 s mission: 100 steps
        options = None if trajectory is None else {"trajectory": {"type": "hover", "duration": trajectory}}
        envs.reset(seed=0, options=options)
        assert _first_truncations(envs, 400) == [expected, expected], (cap, trajectory)
        envs.close()


def test_sb3_adapter_passes_set_options_to_the_next_reset_only():
    from agents.vec_env import make_sb3_vec_env

    x0 = np.zeros(16)
    x0[:3] = [0.5, -0.5, 1.0]
    venv = make_sb3_vec_env("UAVPayload-v0", 2, base="dobc", seed=3)
    plain = make_sb3_vec_env("UAVPayload-v0", 2, base="dobc", seed=3)
    plain.reset()
    venv.set_options([{"initial_state": x0}, {}])
    venv.reset()
    np.testing.assert_array_equal(venv.venv.states[0], x0)
    np.testing.assert_array_equal(venv.venv.states[1], plain.venv.states[1])  # its seed, no options
    venv.set_options({"initial_state": x0})
    venv.reset()
    np.testing.assert_array_equal(venv.venv.states, [x0, x0])
    venv.reset()  # the options were for one reset
    assert not np.array_equal(venv.venv.states[0], x0)


def test_sb3_adapter_attributes_and_methods_are_the_whole_vector_envs():
    from agents.vec_env import make_sb3_vec_env

    venv = make_sb3_vec_env("UAVPayload-v0", 3, base="dobc", seed=0)
    venv.reset()
    calls = []
    venv.venv.count_call = lambda tag: calls.append(tag) or len(calls)
    assert venv.env_method("count_call", "x") == [1, 1, 1] and calls == ["x"]  # once, not once per env
    assert venv.get_attr("ctrl_dt") == [0.01] * 3
    for call in (
        lambda: venv.get_attr("states", indices=[1]),
        lambda: venv.set_attr("ctrl_dt", 0.02, indices=0),
        lambda: venv.env_method("count_call", "y", indices=[0, 2]),
    ):
        with pytest.raises(ValueError, match="rows of one UAVPayloadVectorEnv"):
            call()
    assert calls == ["x"] and venv.venv.ctrl_dt == 0.01


def test_sb3_adapter_names_a_wrong_action_shape():
    from agents.vec_env import make_sb3_vec_env

    venv = make_sb3_vec_env("UAVPayload-v0", 4, base="dobc", seed=0)
    venv.reset()
    for actions, match in ((np.zeros((4, 3)), r"shape \(4, 4\), got \(4, 3\)"), (np.zeros((3, 4)), r"got \(3, 4\)"),
                           (np.full((4, 4), "0"), "real numbers")):  # fmt: skip
        with pytest.raises(ValueError, match=match):
            venv.step(actions)


def test_sb3_adapter_renders_every_row_for_sb3s_render_and_video_recorder(tmp_path):
    # SB3's VecEnv.render() and VecVideoRecorder call get_images(), which the adapter lacked
    # (NotImplementedError); the recorder writes at metadata["render_fps"] (default 30).
    from moviepy import VideoFileClip
    from stable_baselines3.common.vec_env import VecVideoRecorder

    from agents.vec_env import make_sb3_vec_env

    kwargs = {"render_mode": "rgb_array", "ctrl_dt": 0.04}
    venv = make_sb3_vec_env("UAVPayload-v0", 2, base="dobc", seed=0, env_kwargs=kwargs)
    assert venv.metadata["render_fps"] == pytest.approx(25.0)  # 1 / ctrl_dt
    venv.reset()
    frames = venv.get_images()
    assert len(frames) == 2 and all(f.shape == (480, 640, 3) and f.dtype == np.uint8 for f in frames)
    assert venv.render().shape == (960, 640, 3)  # SB3 tiles the two rows' frames, one above the other
    steps = 20
    recorder = VecVideoRecorder(venv, str(tmp_path), record_video_trigger=lambda step: step == 0, video_length=steps)
    recorder.reset()
    for _ in range(steps):
        recorder.step(np.zeros((2, 4), dtype=np.float32))
    recorder.close()
    (video,) = tmp_path.glob("*.mp4")
    with VideoFileClip(str(video)) as clip:
        assert clip.size == [640, 960] and clip.duration == pytest.approx(steps * 0.04, abs=0.04)
    plain = make_sb3_vec_env("UAVPayload-v0", 2, base="dobc", seed=0)
    assert plain.get_images() == [None, None]
    with pytest.warns(UserWarning, match="no `render_mode`"):
        assert plain.render() is None


# Steps: before the first episode of seed 5 ends under this action (at 362 and 738), past the gusts' onsets.
@pytest.mark.parametrize("preset, steps", [("dryden_light", 350), ("gusts", 700)])
def test_a_wind_model_object_given_to_several_environments_is_not_shared(preset, steps):
    # One WindModel object was the same object in every row or env it was given to: Dryden's
    # sampler refused the second row's time ("t must be the next step time"), and a second env's
    # reset redrew the first's gusts mid-episode. Each now flies its own copy, as a preset would.
    from uav_payload_env.wind.models import make_wind

    model = make_wind(preset)
    before = repr(model.to_dict())
    action = np.array([-0.03, 0.0, 0.0, 0.0])

    def winds(envs, seed):
        envs.reset(seed=seed)
        rows = []
        for _ in range(steps):
            _, _, _, _, info = envs.step(np.tile(action, (2, 1)))
            rows.append(np.array(info["wind"]))
        envs.close()
        return np.array(rows)

    expected = winds(gym.make_vec("UAVPayload-v0", 2, vectorization_mode="sync", wind=preset), 5)
    shared = winds(gym.make_vec("UAVPayload-v0", 2, vectorization_mode="sync", wind=model), 5)
    native = UAVPayloadVectorEnv(num_envs=2)
    native.reset(seed=5, options={"wind": model})
    rows = [native.step(np.tile(action, (2, 1)))[4]["wind"].copy() for _ in range(steps)]
    assert np.array_equal(shared, expected) and np.array_equal(np.array(rows), expected)
    assert np.abs(expected[:, 0] - expected[:, 1]).max() > 0  # two rows, two winds
    assert repr(model.to_dict()) == before  # the user's object is left as it was


def test_sb3_adapter_states_the_autoreset_mode_it_sets():
    from agents.vec_env import make_sb3_vec_env

    venv = make_sb3_vec_env("UAVPayload-v0", 2, base="dobc", seed=0)
    assert venv.venv.autoreset_mode is AutoresetMode.SAME_STEP
    assert venv.venv.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP  # gymnasium's wrappers read this


def test_max_episode_steps_none_means_the_mission_in_every_mode():
    """gymnasium's make and make_vec take max_episode_steps=None for the registered limit (the
    mission's end here); the native env read None as "never truncate", so the same config ran
    past the mission in one mode only. "never" now says that. Found by a black-box review
    (2026-12-19)."""
    hover = gym.make("UAVPayloadHover-v0").unwrapped.hover_action

    def first_truncation(**kwargs):
        envs = gym.make_vec("UAVPayloadHover-v0", 1, wind="none", **kwargs)
        envs.reset(seed=0)
        for n in range(1, 1201):
            _, _, terminated, truncated, _ = envs.step(np.tile(hover, (1, 1)).astype(np.float32))
            assert not terminated.any()
            if truncated.any():
                return n
        return None

    assert first_truncation(vectorization_mode="sync", max_episode_steps=None) == 1000
    assert first_truncation(vectorization_mode="vector_entry_point", max_episode_steps=None) == 1000
    assert first_truncation(vectorization_mode="vector_entry_point", max_episode_steps="never") is None
    with pytest.raises(ValueError, match="'never'"):
        UAVPayloadVectorEnv(num_envs=1, max_episode_steps="forever")


def test_bad_seeds_and_adapter_arguments_are_named():
    # Found by a black-box review (2026-12-19): reset(seed=1.5) gave "'float' object is not
    # iterable"; the adapter took residual_penalty="1" and include_d_hat="yes", ignored residual
    # options without a base, and named no parameter for a residual_scale of 2 values.
    from agents.vec_env import make_sb3_vec_env

    envs = UAVPayloadVectorEnv(num_envs=2)
    for seed, match in ((1.5, "seed must be an int, 2 ints or None"), ([1, 2.5], r"seeds must be ints or None, got \[2.5\]"),
                        (True, "seed must be an int")):  # fmt: skip
        with pytest.raises(ValueError, match=match):
            envs.reset(seed=seed)
    for kwargs, match in (
        ({"base": "dobc", "residual_penalty": "1"}, "residual_penalty must be a number, got str"),
        ({"base": "dobc", "include_d_hat": "yes"}, "include_d_hat must be True or False"),
        ({"base": None, "residual": "bogus"}, "residual: only for a residual over a base"),
        ({"base": None, "residual_scale": float("nan")}, "residual_scale: only for a residual over a base"),
        ({"base": "dobc", "residual_scale": [1, 2]}, r"residual_scale must be a number or 4 numbers.*\(2,\)"),
    ):
        with pytest.raises(ValueError, match=match):
            make_sb3_vec_env("UAVPayload-v0", 2, **kwargs)


def test_adapter_arguments_at_their_defaults_written_out_are_taken():
    from agents.vec_env import make_sb3_vec_env

    make_sb3_vec_env("UAVPayload-v0", 2, residual_scale=[0.1] * 4)  # the default, per channel, without a base
    make_sb3_vec_env("UAVPayload-v0", 2, base="dobc", residual_penalty=np.array(0.1))  # a 0-d array


def test_a_wind_model_that_cannot_be_copied_is_used_as_it_is_with_a_warning(tmp_path):
    from uav_payload_env.wind.models import ConstantWind

    class Replayed(ConstantWind):  # a user's model holding an open file
        def __init__(self):
            super().__init__()
            self.log = (tmp_path / "wind.log").open("w")

    model = Replayed()
    with pytest.warns(UserWarning, match="cannot be copied .* must not be given to more than one environment"):
        env = gym.make("UAVPayload-v0", wind=model)
    env.reset(seed=0)
    assert env.unwrapped.wind_model is model
    model.log.close()
