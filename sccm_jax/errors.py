"""Errors a user sees as one clear line from the CLI."""


class SccmError(Exception):
    """Base of the errors raised for bad input or a physical failure."""


class ConfigError(SccmError, ValueError):
    """A configuration file is invalid; the message names the file, the key and the reason."""

    def __init__(self, source: str, key: str, reason: str):
        self.source, self.key, self.reason = source, key, reason
        super().__init__(f"{source}: [{key}] {reason}")


class InputError(SccmError, ValueError):
    """An argument is invalid; the message names it and says why."""

    def __init__(self, name: str, reason: str):
        self.name, self.reason = name, reason
        super().__init__(f"{name}: {reason}")


class PhysicalFailure(SccmError, RuntimeError):
    """The physics failed (slack cable, buckling, divergence); says where and when."""
