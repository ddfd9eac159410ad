"""Models: ALIP math, robot descriptions, symbolic dynamics."""
