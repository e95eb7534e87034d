"""Safety functions: input supervision, plausibility, the output monitor."""
