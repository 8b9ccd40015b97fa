"""The deploy bridge: a real TurtleBot3 speaking the simulator's LCM messages (see deploy/README.md)."""
