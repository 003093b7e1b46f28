"""Therapy sessions: where control meets hardware (architecture.md).

The trial state machine, the real-time loop with its clock, the stimulation map from model input
to pulse width, and the safety supervisor that checks every sample.
"""
