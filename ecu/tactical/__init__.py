"""Tactical layer: the driving-mode state machine (paper sec. 4.1-4.2)."""
