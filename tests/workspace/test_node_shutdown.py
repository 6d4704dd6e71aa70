"""Every node's stop (sar_common.ros.node_main.run_node): on SIGINT it leaves its spin loop
with the context valid and, before its writers go, waits until its readers acknowledged what
it published, so nothing it sent is lost by stopping it. The readers here are real recorder
processes; one that cannot answer (SIGSTOP) leaves samples unacknowledged, which the node
names before it exits 0. (sim_uav has its own main: tests/sim/test_sim_lockstep.py.)
"""
from __future__ import annotations

import signal
import subprocess
import sys

import pytest
from std_msgs.msg import String

from sar_common.ros import qos
from sar_common.ros.node_main import UNACKNOWLEDGED_WARNING
from ros_testlib import RosSession, read_log, start_recorder, unbuffered_ros_env

pytestmark = pytest.mark.slow

TOPIC = "/shutdown_test/chatter"
# A node that publishes reliably at 50 Hz until it is stopped, run by run_node like every node.
TALKER = f"""
import sys
from rclpy.node import Node
from std_msgs.msg import String
from sar_common.ros import qos
from sar_common.ros.node_main import run_node

class Talker(Node):
    def __init__(self):
        super().__init__("talker")
        self.pub = self.create_publisher(String, "{TOPIC}", qos.RELIABLE)
        self.create_timer(0.02, lambda: self.pub.publish(String(data="x" * 64)))

sys.exit(run_node(Talker, "talker"))
"""


def finish(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGCONT)
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("reader_stopped", [False, True], ids=["reader_answers", "reader_stopped"])
def test_a_stopped_node_first_waits_for_its_readers_acknowledgements(reader_stopped, ros_domain, tmp_path):
    session = RosSession(ros_domain)
    reader = start_recorder(tmp_path / "reader.mcap", ros_domain, tmp_path / "reader.log")
    talker_log = tmp_path / "talker.log"
    with open(talker_log, "wb") as log:
        talker = subprocess.Popen([sys.executable, "-c", TALKER], env=unbuffered_ros_env(ros_domain), stdout=log,
                                  stderr=subprocess.STDOUT, start_new_session=True)
    session.watch(reader, tmp_path / "reader.log")
    session.watch(talker, talker_log)
    try:
        heard = session.collect(String, TOPIC, qos.RELIABLE)
        session.spin_until(lambda: len(heard) >= 5 and any(
            i.node_name == "mcap_recorder" for i in session.node.get_subscriptions_info_by_topic(TOPIC)),
            60.0, "the talker's samples and the recorder's subscription")
        session.watched.clear()  # from here on the processes are stopped on purpose
        if reader_stopped:
            reader.send_signal(signal.SIGSTOP)
            seen = len(heard)
            session.spin_until(lambda: len(heard) >= seen + 5, 30.0, "samples sent while the reader cannot answer")
        talker.send_signal(signal.SIGINT)
        session.poll_until(lambda: talker.poll() is not None, 30.0)
        log = read_log(talker_log)
        assert talker.returncode == 0, log[-3000:]
        if reader_stopped:
            assert UNACKNOWLEDGED_WARNING in log and TOPIC in log, log[-3000:]
        else:
            assert UNACKNOWLEDGED_WARNING not in log, log[-3000:]
    finally:
        finish(talker)
        finish(reader)
        session.close()
