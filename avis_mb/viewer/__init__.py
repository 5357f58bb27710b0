"""The meshcat browser viewer: scene from the URDF, replay of run logs, live view (imports the model and run logs)."""
