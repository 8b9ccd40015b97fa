"""TD3 and what it learns with: networks, replay, augmentation, policy files."""
