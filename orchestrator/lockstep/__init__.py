"""The deterministic lockstep runner: every node of a run in one thread on the memory bus."""
