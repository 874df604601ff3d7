"""The ``emdyn`` command: a thin layer over the functions a user calls from Python
(:mod:`emdyn.cli.main` parses and dispatches, :mod:`emdyn.cli.args` checks arguments)."""
