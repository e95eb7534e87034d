"""Buses: bus specs, the private-namespace launcher, the logger."""
