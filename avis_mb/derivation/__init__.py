"""Independent derivations of the equations of motion and the cross-checks against Pinocchio (imports the model only)."""
