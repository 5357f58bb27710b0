"""The simulated plant: mechanics, sensors and actuators, floor motion (imports the model only)."""
