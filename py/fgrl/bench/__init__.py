"""Benchmarks: `fgrl-bench NAME [--json]`; the last line of --json is one JSON object."""
