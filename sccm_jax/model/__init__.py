"""Model layer: pure jax.numpy physics over the `Arm` pytree (no I/O)."""
