"""Simulators: reduced-order ALIP and MuJoCo Cassie."""
