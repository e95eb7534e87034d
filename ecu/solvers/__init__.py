"""QP solver infrastructure shared by planning and control (OSQP)."""
