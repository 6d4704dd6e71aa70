"""QoS profiles used across the graph (one definition each)."""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# Static state (terrain, search area, prior): late joiners get the last sample.
LATCHED = QoSProfile(
    depth=1,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

# Mission data that must not be dropped (captures, setpoints, status, fields).
RELIABLE = QoSProfile(
    depth=50,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

# Large fields published at a low rate: only the latest matters.
LATEST = QoSProfile(
    depth=1,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

# Camera captures: every one changes coverage and eta. Transient local with a history deep
# enough for a whole mission (an image every ~2 s): a reader cut off by a radio link for
# longer than the DDS lease is matched again as a late joiner and gets every capture it
# missed (duplicates are dropped by sequence); a shorter cut is repaired by reliability.
CAPTURES = QoSProfile(
    depth=10000,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

# Odometry: reliable, and transient local with a few seconds of history (50 steps, 5 s at
# 10 Hz: more than one planning epoch). A ground station matched again after a radio cut
# longer than the DDS lease gets the steps published before its side of the match
# completed, the latest epoch boundary among them, so the lockstep planner can catch up.
# Volatile readers (controller, coverage, viz) match it as well.
ODOMETRY = QoSProfile(
    depth=50,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

# The pose (at the simulator's pose_period, 0.5 s): the same, since the lockstep planner's
# epochs are poses (50 of them: 25 s of history).
POSE = ODOMETRY
