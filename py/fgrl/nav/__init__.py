"""Mapless navigation: the environment over LCM, its reward, and the TD3 agent."""
