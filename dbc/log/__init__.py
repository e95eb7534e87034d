"""Logs: the canlog tool, reading, decoding, statistics."""
