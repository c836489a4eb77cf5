"""Batched studies over the library: each a function of an `Arm` and a study description."""
