"""The bus edge of the ECU: frames to state (rx) and state to frames (tx)."""
