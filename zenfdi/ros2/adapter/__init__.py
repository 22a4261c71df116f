"""The ROS 2 adapter, a role of its own (``zenfdi ros2``): :mod:`~zenfdi.ros2.adapter.ros` (its ROS 2 node),
:mod:`~zenfdi.ros2.adapter.outlet` (out: estimates, diagnostics, alarms), :mod:`~zenfdi.ros2.adapter.team`
(in: a real team in the plant's place), :mod:`~zenfdi.ros2.adapter.process` (the shell). It may import
the shared modules and the plant's pure core; nothing imports it but the CLI."""
