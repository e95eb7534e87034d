"""Calibration: the validating YAML loader, the vehicle, the road and the ECU's calibration
schemas (the only part of the ECU the plant imports), with their YAML as package data in
``data/`` (found through :mod:`ecu.calib.bundled`): the only source of the calibration values."""
