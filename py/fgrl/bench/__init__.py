"""Benchmarks: `fgrl-bench NAME [--json]`; the last line of --json is one JSON object."""


class Unavailable(RuntimeError):
    """A benchmark that cannot run here (an optional dependency missing): fgrl-bench exits 2."""
