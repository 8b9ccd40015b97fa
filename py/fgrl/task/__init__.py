"""The navigation task: observation, action, reward, termination, and the Gymnasium environment."""
