"""The numba-compiled kernels, each the counterpart of a readable NumPy module (one convention).

The readable modules sit at the top of the package, named for their role; the kernel that
computes the same thing compiled sits here under the same role name, and tests check each pair:

| compiled kernel | readable NumPy version | checked by |
|---|---|---|
| `kernels.dynamics`: accelerations, drag, RK5 steps, `step_single`, `step_batch` | `dynamics`, `wind.drag`, `simulation.plant_step` | tests/test_compiled.py |
| `kernels.generated_model`: the generated M(q), h(q, q_dot), Q | `_generated_model` (written by tools/derive_model.py) | tests/test_compiled.py |
| `kernels.env_step`: action scaling, observation, preview, drag, termination and reward of a step | `actuators`, `observation`, `wind.drag`, the `UAVPayloadEnv` docstring | tests/test_compiled.py |
| `kernels.vector_step`: the vector env's whole step in one call (common case) | the general path of `vector_env.UAVPayloadVectorEnv.step`, `metrics.EpisodeRecorder.add` | tests/test_vector_env.py |

The Dryden turbulence step (`wind.models.dryden_step`) and the discrete gusts
(`wind.models._gust_wind_into`) have no NumPy twin: each is the one implementation, compiled so
that the single and the vector env share its arithmetic (the gust profile is checked against
hand-computed values, tests/test_wind_models.py).

Outside this package, `agents.held_step` runs the residual adapter's agent step (baseline,
residual and `vector_step.step_rows`) in one call; tests/test_held_step.py checks it against the
adapter's general path.
"""
