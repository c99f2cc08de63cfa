"""Training tasks: the mixtures' parts, their rows and names, and a mixture's rows against the
vector env of each part alone."""

import numpy as np
import pytest

import uav_payload_env
from agents.tasks import TASKS, TaskPart, make_task_env, split_rows, task_parts
from agents.vec_env import make_sb3_vec_env


@pytest.mark.parametrize("n_envs", [3, 6, 7, 16, 96])
def test_rows_follow_the_weights_and_every_part_has_one(n_envs):
    parts = (
        TaskPart("UAVPayload-v0"),
        TaskPart("UAVPayloadHover-v0", weight=2.0),
        TaskPart("UAVPayload-v0", weight=0.5),
    )
    rows = split_rows(n_envs, parts)
    assert sum(rows) == n_envs and min(rows) >= 1
    exact = n_envs * np.array([1.0, 2.0, 0.5]) / 3.5
    assert np.all(np.abs(np.array(rows) - exact) < 1.0 + 1e-12)


def test_a_mixture_needs_a_row_per_part():
    with pytest.raises(ValueError, match="needs at least 6 environments, got 5"):
        split_rows(5, TASKS["all-conditions"])


@pytest.mark.parametrize("task", sorted(TASKS))
def test_every_part_of_a_mixture_is_a_registered_id_under_its_own_name(task):
    parts = task_parts(task)
    labels = [p.label for p in parts]
    assert len(set(labels)) == len(labels), labels
    assert all(p.env_id in uav_payload_env.ENV_IDS for p in parts)


def test_all_conditions_holds_every_registered_mission_as_registered():
    as_registered = {p.env_id for p in TASKS["all-conditions"] if not p.kwargs}
    assert as_registered == set(uav_payload_env.ENV_IDS) - {"UAVPayloadRandomized-v0"}
    # and the randomized parts of all-tasks
    assert {p.to_dict()["env_id"] for p in TASKS["all-tasks"]} <= {p.env_id for p in TASKS["all-conditions"]}


def test_part_names_are_recorded_only_where_given():
    assert "name" not in TaskPart("UAVPayload-v0").to_dict()
    assert TaskPart("UAVPayload-v0", name="x").to_dict()["name"] == "x"


def test_a_mixtures_rows_are_its_parts_vector_envs_seeded_where_they_sit():
    """Row i of the mixture equals its part's own vector env seeded seed + i over a few steps of
    the same actions; the mixture reports the parts under their labels."""
    task, n_envs, seed = "all-conditions", 7, 11
    mixture = make_task_env(task, n_envs, seed=seed)
    parts = task_parts(task)
    assert mixture.names == [p.label for p in parts]
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-0.2, 0.2, (n_envs, 4)).astype(np.float32) for _ in range(5)]
    obs = [mixture.reset()]
    for a in actions:
        obs.append(mixture.step(a)[0])
    for j, (part, rows) in enumerate(zip(parts, split_rows(n_envs, parts), strict=True)):
        start = int(mixture.offsets[j])
        alone = make_sb3_vec_env(part.env_id, rows, env_kwargs=dict(part.kwargs), seed=seed + start)
        expected = [alone.reset()]
        for a in actions:
            expected.append(alone.step(a[start : start + rows])[0])
        for k, (got, want) in enumerate(zip(obs, expected, strict=True)):
            np.testing.assert_array_equal(got[start : start + rows], want, err_msg=f"part {part.label}, step {k}")
