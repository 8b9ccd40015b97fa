"""Greedy evaluation of trained policies (fgrl-eval)."""

EVAL_LAYOUT_SEED = 10_000
"""Models trained with seed S are evaluated on the layouts of seed EVAL_LAYOUT_SEED + S: layouts no
training ever plays (training layouts are drawn from seed S's own stream)."""
