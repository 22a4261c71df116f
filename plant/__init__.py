"""The plant: integrates every robot, applies faults and noise, publishes noisy poses."""
