"""Old name of `uav_payload_env.kernels.generated_model`, kept while baselines/batched.py imports it."""

from .kernels.generated_model import bias_vector, generalized_forces, mass_matrix_flat

__all__ = ["bias_vector", "generalized_forces", "mass_matrix_flat"]
