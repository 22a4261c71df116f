"""Accommodation after isolation (issue 23; docs/accommodation.md): pure logic shared by the lockstep
runner and the agent node.

- :mod:`.decision`: the team decision, a book of every observer's flags flooded over the graph, and
  the rule that turns it into an exclusion at an agreed tick;
- :mod:`.slots`: the formation re-spaced for the robots that remain, slots reassigned without crossing;
- :mod:`.reduced`: the reduced team's graph, its thresholds with the error bound carried across the
  switch, and which single exclusions a graph survives;
- :mod:`.compensation`: a flagged robot's estimator of its own additive fault.
"""
