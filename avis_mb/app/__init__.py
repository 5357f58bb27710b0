"""The application layer: scenarios, CLI, summaries and figures; the only layer that wires controllers,
identification and a plant together.
"""
