"""The baselines' numba kernels, as `uav_payload_env.kernels` holds the plant's.

| kernel module | what it computes | readable form | checked by |
|---|---|---|---|
| `control_law` | the control law of Eqs. 22-30 for rows of states | `baselines.controllers`, tests/reference_controllers.py | tests/test_batched.py |
| `observer` | the disturbance observer of Eqs. 17-18 (RK5 over a sample period) | `baselines.observer`, tests/reference_controllers.py | tests/test_batched.py, tests/test_observer_bits.py |
| `policy` | a `BaselinePolicy` step: observation, observer, control law, action | `baselines.policy`, `uav_payload_env.observation` | tests/test_batched.py, tests/test_held_step.py |

`baselines.batched` wraps them in the batched controller and observer classes. The kernels take
their arrays as named tuples (`ControlLawScratch`, `ObserverArrays`, `PolicyArrays`); numba
passes a tuple's members as it passes separate arguments.
"""
