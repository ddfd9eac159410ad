"""Controllers that keep state across ticks."""
