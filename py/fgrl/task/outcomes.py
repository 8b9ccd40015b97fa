"""How an episode can end: "success", "collision", "timeout" (fgrl.task.episode.judge), or this."""

# An episode the simulator's death interrupted: logged, played again on the same layout,
# and counted nowhere (not in zeta, phi, curves or the episode count).
ABORTED = "aborted"
