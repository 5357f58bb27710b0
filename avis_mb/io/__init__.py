"""I/O: the read/step/write interface, the loop runner, run logs, the network back-end, replay and pacing.

Imports the model and, for the simulated back-end and the plant server, the simulation.
"""
