"""The harness's MissionMonitor over real DDS: the simulated time is the first UAV's pose stamp
(not every step's /clock), a pose that is no PoseStamped leaves it as it was, the ground's
link watch hears each aircraft through its pose, and the wait at the end for the detectors'
answers to their UAVs' last captures."""
from __future__ import annotations

import pytest

from sar_mission.harness import MissionMonitor
from sar_mission.link_watch import LinkWatch
from wait_testlib import wait_until

pytestmark = pytest.mark.slow


def test_sim_time_follows_the_first_uavs_pose_and_bad_bytes_leave_it(new_ros_context):
    import rclpy
    from geometry_msgs.msg import PoseStamped

    from sar_common import names
    from sar_common.ros import qos

    context, domain = new_ros_context()
    monitor = MissionMonitor(domain, sim_uav_id="uav0", link_watch=LinkWatch(["uav1"]))
    node = rclpy.create_node("pose_source", context=context)
    try:
        pubs = {u: node.create_publisher(PoseStamped, names.uav_topic(u, names.POSE), qos.POSE)
                for u in ("uav0", "uav1")}
        matched = lambda: all(p.get_subscription_count() >= 1 for p in pubs.values())  # noqa: E731
        assert wait_until(matched, 20.0), "monitor not matched"

        def pose(sec: int, nanosec: int = 0) -> PoseStamped:
            msg = PoseStamped()
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
            msg.header.frame_id = names.MAP_FRAME
            return msg

        pubs["uav0"].publish(pose(12, 500_000_000))
        assert wait_until(lambda: monitor.snapshot()[0] == pytest.approx(12.5), 20.0), monitor.snapshot()
        # another UAV's pose is heard by the link watch but does not set the simulated time
        pubs["uav1"].publish(pose(40))
        # bytes that are no PoseStamped: ignored (logged), the time stays, the monitor goes on
        pubs["uav0"].publish(b"\x00\x01\x00\x00\x07")
        pubs["uav0"].publish(pose(13))
        assert wait_until(lambda: monitor.snapshot()[0] == pytest.approx(13.0), 20.0), monitor.snapshot()
        # bytes that are no PoseStamped were not counted as a pose heard
        assert monitor.poses_heard["uav0"] == 2
        assert wait_until(lambda: monitor.poses_heard["uav1"] == 1, 20.0), monitor.poses_heard
        # time never runs backwards on an older (repaired, late) pose: once it is taken
        pubs["uav0"].publish(pose(11))
        assert wait_until(lambda: monitor.poses_heard["uav0"] == 3, 20.0), monitor.poses_heard
        assert monitor.snapshot()[0] == pytest.approx(13.0)
        # uav1, silent since its pose at t = 40 s: the link watch's timer declares it lost
        lost_heard = lambda: any(e["event"] == "link_lost" for e in monitor.link_events)  # noqa: E731
        assert wait_until(lost_heard, 20.0), monitor.link_events
        (lost,) = [e for e in monitor.link_events if e["event"] == "link_lost"]
        assert lost["uav_id"] == "uav1" and lost["t"] == 40.0
        assert monitor.links_lost() == {"uav1": 40.0}  # what a stall's reason names
    finally:
        node.destroy_node()
        monitor.close()


def test_the_end_waits_for_each_detectors_answer_to_its_latest_capture(new_ros_context):
    import threading
    import time

    import rclpy
    from sar_interfaces.msg import CameraCapture, DetectionArray

    from sar_common import names
    from sar_common.ros import qos

    context, domain = new_ros_context()
    monitor = MissionMonitor(domain, sim_uav_id="uav0", detector_uav_ids=["uav0", "uav1"])
    node = rclpy.create_node("camera_and_detector", context=context)
    try:
        captures = {u: node.create_publisher(CameraCapture, names.uav_topic(u, names.CAMERA_CAPTURE), qos.CAPTURES)
                    for u in ("uav0", "uav1")}
        answers = {u: node.create_publisher(DetectionArray, names.uav_topic(u, names.DETECTIONS), qos.RELIABLE)
                   for u in ("uav0", "uav1")}
        pubs = [*captures.values(), *answers.values()]
        assert wait_until(lambda: all(p.get_subscription_count() >= 1 for p in pubs), 20.0), "monitor not matched"

        def stamped(msg_type: type, uav_id: str, sec: int):
            msg = msg_type()
            msg.header.stamp.sec, msg.uav_id = sec, uav_id
            return msg

        assert monitor.wait_for_detections(0.1) == {}  # nothing captured: nothing to wait for
        for sec in (2, 4):
            captures["uav0"].publish(stamped(CameraCapture, "uav0", sec))
        captures["uav1"].publish(stamped(CameraCapture, "uav1", 2))
        answers["uav0"].publish(stamped(DetectionArray, "uav0", 2))
        answers["uav0"].publish(b"\x00\x01")  # no header: ignored
        expected = {"uav0": 4.0, "uav1": 2.0}
        assert wait_until(lambda: monitor.unanswered_captures() == expected, 20.0), monitor.unanswered_captures()
        # answers still coming: the wait goes on past the idle timeout's length in total
        def answer_later() -> None:
            time.sleep(0.6)
            answers["uav1"].publish(stamped(DetectionArray, "uav1", 2))
            time.sleep(0.6)
            answers["uav0"].publish(stamped(DetectionArray, "uav0", 4))

        thread = threading.Thread(target=answer_later)
        thread.start()
        try:
            assert monitor.wait_for_detections(idle_timeout=20.0) == {}
        finally:
            thread.join()
        # a capture never answered: given up after the idle timeout, and named
        captures["uav1"].publish(stamped(CameraCapture, "uav1", 6))
        assert wait_until(lambda: monitor.unanswered_captures() == {"uav1": 6.0}, 20.0)
        started = time.monotonic()
        assert monitor.wait_for_detections(idle_timeout=0.3) == {"uav1": 6.0}
        assert time.monotonic() - started >= 0.3
    finally:
        node.destroy_node()
        monitor.close()


def test_close_stops_the_spin_thread_before_it_destroys_the_node(new_ros_context):
    """Destroying the node while the other thread still spins could wait forever for a
    publisher in use (a harness hung so once after its mission, in a busy CI run)."""
    _context, domain = new_ros_context()
    monitor = MissionMonitor(domain, sim_uav_id="uav0", link_watch=LinkWatch(["uav1"]))
    spinning_at_destroy = []
    destroy = monitor._node.destroy_node

    def destroy_after_checking() -> None:
        spinning_at_destroy.append(monitor._thread.is_alive())
        destroy()

    monitor._node.destroy_node = destroy_after_checking
    assert wait_until(lambda: monitor._thread.is_alive(), 5.0)
    monitor.close()
    assert spinning_at_destroy == [False]
    assert not monitor._thread.is_alive()
