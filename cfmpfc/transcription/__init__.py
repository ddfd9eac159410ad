"""Problem builders: turn models, terrain and settings into solver data."""
