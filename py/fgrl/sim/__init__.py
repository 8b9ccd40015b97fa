"""The simulator's client side: the robot client and the worlds it sends."""
