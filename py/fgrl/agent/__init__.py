"""fgrl-agent: one TD3 learner on one robot, federated or alone."""
