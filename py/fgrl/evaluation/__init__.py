"""Greedy evaluation of trained policies (fgrl-eval)."""
