"""The autopilot's own geofence: the fence items, the mission-protocol transfer against
the simulator (upload, read back, compare), the ceiling parameter, and the simulator's
breach action catching a companion that flies out (the bridge's guard bypassed)."""
import pytest
from mavlink_testlib import FAST, HOST, Streamer, wait_until

from mavlink_bridge import fence, frames


def _square(geo, half, cx=0.0, cy=0.0):
    corners = ((-half, -half), (half, -half), (half, half), (-half, half))
    return [geo.enu_to_global_int((cx + x, cy + y, 0.0))[:2] for x, y in corners]


def test_items_compare_and_validate():
    items = fence.fence_items([(1, 2), (3, 4), (5, 6)], [[(7, 8), (9, 10), (11, 12), (13, 14)]])
    assert [i.command for i in items] == [fence.INCLUSION] * 3 + [fence.EXCLUSION] * 4
    assert [i.vertex_count for i in items] == [3] * 3 + [4] * 4
    fence.validate_items(items)
    assert fence.compare(items, list(items)) == []
    moved = list(items)
    moved[1] = fence.FenceItem(fence.INCLUSION, 3, 0, 3 + 50, 4)
    assert "item 1" in fence.compare(items, moved)[0]
    assert "read back" in fence.compare(items, items[:-1])[0]
    with pytest.raises(ValueError, match="at least 3"):
        fence.fence_items([(1, 2), (3, 4)])
    with pytest.raises(ValueError, match="whole polygon"):
        fence.validate_items(items[:5])
    assert fence.ceiling_above_home(250.0, 60.0, 240.0) == pytest.approx(70.0)
    assert fence.ceiling_above_home(250.0, 0.0, 240.0) is None
    with pytest.raises(ValueError, match="above it"):
        fence.ceiling_above_home(250.0, 10.0, 300.0)


def test_upload_read_back_and_breach(sim_factory, session_factory):
    sim = sim_factory(14655, start_height=10.0, heartbeat_rate=5.0, params={"COM_OF_LOSS_T": 0.5, "GF_ACTION": 2})
    s = session_factory(f"udpout:{HOST}:14655", **FAST)
    assert s.wait_for_heartbeat(3.0)
    geo = frames.GeoFrame(sim.home)
    items = fence.fence_items(_square(geo, 20.0), [_square(geo, 3.0, -12.0, -12.0)])
    s.upload_fence(items)
    assert sim.fence_items == items
    assert fence.compare(items, s.download_fence()) == []
    assert s.set_param("GF_MAX_VER_DIST", 30.0) == pytest.approx(30.0)
    # an autopilot that kept something else: the comparison says where
    sim.fence_items[2] = fence.FenceItem(fence.INCLUSION, 4, 0, items[2].lat_e7 + 1000, items[2].lon_e7)
    assert "item 2" in fence.compare(items, s.download_fence())[0]
    s.upload_fence(items)
    # the companion flies east at 4 m/s straight through the fence: the autopilot holds
    with Streamer(s, velocity_ned=(0.0, 4.0, 0.0), rate=10.0):
        assert s.start_offboard(timeout=5.0), s.events
        assert wait_until(lambda: sim.counters["fence_breaches"] == 1, 10.0), (sim.state, sim.mode_name)
        assert sim.mode_name == "AUTO.LOITER" and 19.0 < sim.state.x < 23.0
        assert wait_until(lambda: bool(s.suspended_reason), 2.0)  # the session lets go, no fight
    # the autopilot's STATUSTEXT: the session hands its events to a thread of their own
    # (event_dispatch), so the event can come after the heartbeat that suspended it
    assert wait_until(lambda: any("Geofence violated" in tx for _, tx in s.events), 5.0), s.events
