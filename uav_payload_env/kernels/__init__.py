"""The numba-compiled kernels, each the counterpart of a readable NumPy module (one convention).

| compiled kernel | readable NumPy version | checked by |
|---|---|---|
| `kernels.dynamics`: accelerations, drag, RK5 steps, `step_single`, `step_batch` | `dynamics`, `wind.drag`, `simulation.plant_step` | tests/test_compiled.py |
| `kernels.generated_model`: the generated M(q), h(q, q_dot), Q | `_generated_model` (written by tools/derive_model.py) | tests/test_compiled.py |
| `kernels.env_step`: action scaling, observation, preview, drag, termination and reward of a step | `actuators`, `observation`, `wind.drag`, the `UAVPayloadEnv` docstring | tests/test_compiled.py |
| `kernels.vector_step`: the vector env's whole step in one call (common case) | the general path of `vector_env.UAVPayloadVectorEnv.step`, `metrics.EpisodeRecorder.add` | tests/test_vector_env.py |

The Dryden step (`wind.dryden.dryden_step`) and the gusts (`wind.gust.gust_wind_at`) are compiled
beside their models, the one implementation the single and the vector env share. Outside this
package, `baselines.kernels` holds the control law and observer, and `agents.held_step` runs the
residual adapter's agent step in one call (tests/test_held_step.py).

Bundles. The kernels take their arrays as named tuples (`vector_step.StepSettings`,
`VectorState`, `StepOutputs`, `metrics.RecorderArrays`, `wind.fused.FusedWindArrays`, ...);
inside compiled code a tuple's members travel as separate arguments would. Two costs remain, at
the edges. From Python, numba's dispatcher types a named tuple at every call by its members and
field names (4.2 us for 33 arrays, against 1.4 us for the plain tuple of the same arrays), so
Python hands the entry points the plain tuple (`tuple(bundle)`) and they name it again on entry.
And numba increfs every array of a tuple argument at each call, so a function called once per
row takes the parts of a bundle it reads, not the whole bundle
(`baselines.kernels.policy.split_policy_arrays`), and reads their members in place
(`env.states[i]`): a member bound to a name costs one more incref per call.
"""
