"""Config layer: TOML files -> validated dataclasses and `Arm` pytrees.

One reader (`fields.Fields`, `fields.read_toml`) raises every `ConfigError` (file, key, reason).
"""
