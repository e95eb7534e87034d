"""Control layer: prediction models, LTV-MPC, ACC, actuation (paper sec. 3)."""
