"""Robot agents: the observer, control law, residuals and thresholds (pure core) and their process shell."""
