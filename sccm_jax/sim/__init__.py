"""Simulation layer: integrators, rollout drivers, planning, optimizers."""
