"""cfmpfc: Cascaded-Fidelity Model Predictive Footstep Control for underactuated bipeds.

Layers (imports flow downwards only, see design/ARCHITECTURE.md):
terrain, models -> transcription, sqp, perception -> control -> sim, viz, hardware -> cli.
"""

__version__ = "0.1.0"
