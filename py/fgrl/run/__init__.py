"""fgrl-launch: a run's processes, their supervision, progress and pictures."""
