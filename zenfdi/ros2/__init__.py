"""rmw_zenoh's conventions, pure: how a ROS 2 node speaks over Zenoh, so that zenfdi can be one.

No ROS is needed: the facts come from ros2/rmw_zenoh (docs/design.md and rmw_zenoh_cpp/src/detail:
liveliness_utils.cpp, attachment_helpers.cpp, qos.cpp, rmw_publisher_data.cpp) as shipped for
:data:`DISTRIBUTION`, and the message definitions, CDR and RIHS01 type hashes from ``rosbags``
(its ROS 2 Jazzy type store). See docs/ros2.md.

- :mod:`zenfdi.ros2.topics`: topic names, DDS type names, type hashes, data keys;
- :mod:`zenfdi.ros2.graph`: liveliness tokens (node, publisher, subscription), QoS as rmw_zenoh
  writes it in a token, the GID of an entity;
- :mod:`zenfdi.ros2.attachment`: the attachment every sample carries;
- :mod:`zenfdi.ros2.messages`: CDR codecs of the few message types zenfdi sends and reads.

The adapter process that uses them (``zenfdi ros2``) is :mod:`zenfdi.ros2.adapter`, a role of its own.
"""

from __future__ import annotations

DISTRIBUTION = "jazzy"  # the ROS 2 distribution whose conventions (and message definitions) are followed
