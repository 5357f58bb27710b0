"""controllers package of avis."""
