"""Optional dependencies (the package's extras): the error a command gives without one."""


class MissingExtra(RuntimeError):
    """An optional dependency a command needs is not installed (the message says which)."""
