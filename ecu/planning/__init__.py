"""Planning layer: path QP, speed plan, lane-change references (paper sec. 2)."""
