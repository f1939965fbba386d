"""Test configuration: float64 by default, so references can be compared to ~1e-12.

Float32 behaviour is tested by passing float32 arrays explicitly: jaxkin keeps the
dtype of floating inputs.
"""

import jax

jax.config.update("jax_enable_x64", True)
