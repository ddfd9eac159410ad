"""Visualisation: meshcat scenes and matplotlib plots."""
