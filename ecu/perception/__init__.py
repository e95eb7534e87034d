"""Perception: object tracking in road coordinates (pure; used by tactical, planning, control
and safety)."""
