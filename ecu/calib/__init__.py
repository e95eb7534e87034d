"""Calibration: the validating YAML loader, the vehicle, the road and the ECU's calibration
schemas (the only part of the ECU the plant imports)."""
