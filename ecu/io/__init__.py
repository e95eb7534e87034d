"""The bus edge of the ECU: frames to state (rx, carstate) and state to frames (carcontroller)."""
