"""The simulator: worlds, robots, sensors and the recorder. The estimator never imports it."""
