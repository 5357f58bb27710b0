"""identification package of avis."""
