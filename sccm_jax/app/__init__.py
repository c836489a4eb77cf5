"""Application layer: cli, report, io, plots (the only code that prints or writes files)."""
