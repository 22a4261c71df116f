# The paper's simulation (Sec. IV: 5 robots, robot 3 gets an additive fault at t = 20 s, robot 2 stops at
# t = 30 s) on a real team over ROS 2: the plant is whatever publishes each robot's pose on
# /robot<i>/pose (geometry_msgs/msg/PoseStamped, the robot's axle, in the world frame) and obeys
# /robot<i>/cmd_vel (geometry_msgs/msg/Twist, unicycles), through the ROS 2 adapter (zenfdi ros2), which
# also publishes every robot's estimate and FDI state under /zenfdi. The faults are still injected by the
# adapter (actuator faults on the outgoing command). Robots start where the placement puts them
# (facing +x); tests/support/fake_ros2.py is such a team, written with zenoh-python. See docs/ros2.md.
name: paper-experiment-ros2
seed: 0
duration: 60.0
robots:
  count: 5
  placement: {kind: uniform_box, center: [1.5, 2.0], size: [2.0, 2.0]}
  heading: 0.0
graph:
  kind: arcs
  arcs: [[1, 2], [2, 3], [3, 4], [4, 5], [5, 1], [4, 2]]
plant:
  kind: ros2
  model: unicycle
  offset: 0.05
  rate: 200.0
  measurement_noise: 0.05
  model_uncertainty: 0.05
  team:
    pose: /robot{i}/pose
    pose_type: PoseStamped
    cmd_vel: /robot{i}/cmd_vel
    stamp: header
    pose_rate: 50.0
    command_rate: 50.0
agents:
  rate: 50.0
  k_o: 2.0
  k_c: 1.3
task:
  centroid: {kind: sinusoid, center: [1.5, 2.0], velocity: [0.05, 0.0], amplitude: [0.0, 0.5], omega: 0.157}
  formation:
    - {kind: line, t: 0.0, spacing: 0.4, direction: [0.0, 1.0]}
faults:
  - {robot: 3, kind: additive, vector: [0.3, 0.3], start: 20.0}
  - {robot: 2, kind: stop, start: 30.0}
thresholds:
  mode: exact
  clear_hold: 1.0
ros2:
  domain: 0
  namespace: /zenfdi
