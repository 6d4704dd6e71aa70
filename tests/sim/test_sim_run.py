"""sim_uav's run without ROS (sim_uav.sim_run, LockstepWaits.take_setpoint, loop.config_line):
the startup's order, the lockstep and free-running loops to max_sim_time with their events,
a missed setpoint, and what a setpoint answers, on a real SimWorld and a scripted waiter;
the outputs record what the node would publish and play an instant controller and coverage node."""
from __future__ import annotations

import math

import numpy as np

from sim_uav import world as w
from sim_uav.loop import LoopConfig, config_line, start_line
from sim_uav.sim_run import PHASE_EVENT_STEPS, Outputs, SimRun

from test_sim_loop_units import ScriptedWaiter, waits_for
from test_sim_world import GRID, GROUND, ZONES, make_world, package_defaults


class Recorder:
    """The node's publishers: records each output (with the sim time) in one list; as the
    controller, answers each published state with ``setpoint`` unless ``silent_at`` holds;
    as the coverage node, acknowledges each capture at once."""

    def __init__(self, world: w.SimWorld, setpoint=(1.0, 0.0, 0.0, 0.0), silent_at=lambda now_ns: False) -> None:
        self.world, self.setpoint, self.silent_at = world, setpoint, silent_at
        self.calls: list[tuple[str, int]] = []
        self.captures: list[w.Capture] = []
        self.waits = None  # set once the waits exist

    def outputs(self) -> Outputs:
        return Outputs(self.state, self.capture, self.ground_truth,
                       lambda: self.calls.append(("static_tf", self.world.now_ns)))

    def ground_truth(self) -> None:
        self.calls.append(("ground_truth", self.world.now_ns))
        self.world.ground_truth()  # as the node does: the next is due a period later

    def state(self) -> None:
        now = self.world.now_ns
        self.calls.append(("state", now))
        if self.world.config.lockstep and not self.silent_at(now):
            for v in self.world.vehicles:
                self.waits.take_setpoint(v, now, *self.setpoint, "map")

    def capture(self, captures: list[w.Capture]) -> list[w.SimVehicle]:
        self.captures += captures
        due = list(dict.fromkeys(c.vehicle for c in captures))
        self.waits.status_heard({v.uav_id: v.captures_sent for v in due})
        return due


def sim_run(world: w.SimWorld, config: LoopConfig, waiter: ScriptedWaiter | None = None, **recorder_kwargs):
    waiter = waiter or ScriptedWaiter()
    waiter.blocked_time = 0.0
    waits, log, events = waits_for(world, waiter, timeout=config.lockstep_timeout)
    recorder = Recorder(world, **recorder_kwargs)
    recorder.waits = waits
    return SimRun(waits, config, recorder.outputs()), recorder, log, events


# --------------------------------------------------------------------------- setpoints
def test_take_setpoint_answers_what_is_flown_and_logs_rejections():
    world = make_world(uav_ids=["uav0"])
    v = world.vehicles[0]
    waits, log, _ = waits_for(world, ScriptedWaiter())
    waits.take_setpoint(v, world.now_ns, 2.0, 0.0, 0.0, 0.0, "map")
    first = waits.answered_wall["uav0"]
    assert first > 0.0 and v.answered_ns == 0 and v.held.vx == 2.0 and log.lines == []
    world.advance()
    waits.take_setpoint(v, 0, 3.0, 0.0, 0.0, 0.0, "map")  # stale: ignored, nothing answered or logged
    assert waits.answered_wall["uav0"] == first and v.held.vx == 2.0 and log.lines == []
    waits.take_setpoint(v, world.now_ns + world.dt_ns, 3.0, 0.0, 0.0, 0.0, "map")  # future: logged, not answered
    assert waits.answered_wall["uav0"] == first and v.answered_ns == 0
    assert log.texts("error")[0].startswith("uav0: setpoint stamped 0.200 s is ahead of the sim (0.100 s)")
    waits.take_setpoint(v, world.now_ns, math.nan, 0.0, 0.0, 0.0, "map")  # hover is flown: answered, logged
    assert waits.answered_wall["uav0"] >= first and v.answered_ns == world.now_ns and v.held.vx == 0.0
    assert log.texts("error")[1] == "uav0: non-finite setpoint at t=0.100 s: flying hover (1 so far)"


def test_config_line_names_the_fleet_and_the_stepping():
    world = make_world(uav_ids=["uav0", "uav1"])
    assert config_line(world, LoopConfig(max_sim_time=12.5, lockstep_timeout=3.0)) == (
        "2 UAV(s) ['uav0', 'uav1'], dt 0.1 s, lockstep True (timeout 3.0 s), coverage ack True, "
        "max sim time 12.5; waiting for /terrain/elevation")
    assert "max sim time unlimited;" in config_line(world, LoopConfig())


# --------------------------------------------------------------------------- startup
def test_startup_waits_for_terrain_then_starts_and_waits_for_the_peers():
    world = w.SimWorld.from_parameters({**package_defaults(), "uav_ids": ["uav0"], "start_height": 30.0})
    present: list[str] = []
    waiter = ScriptedWaiter([lambda: world.set_terrain(GRID, np.full(GRID.shape, GROUND)),
                             lambda: present.append("controller")])
    run, recorder, log, _ = sim_run(world, LoopConfig(startup_timeout=30.0), waiter)
    run.startup(lambda: [] if present else ["controller of uav0"])
    assert world.vehicles[0].state.z == GROUND + 30.0
    assert log.texts("info") == [start_line(world.vehicles[0])]
    assert log.texts("warning") == [] and log.texts("error") == []
    assert recorder.calls == [("static_tf", 0)]  # no people placed: no ground truth yet


def test_startup_with_images_waits_for_the_area_and_names_who_is_missing():
    world = w.SimWorld.from_parameters({**package_defaults(), "uav_ids": ["uav0"]})
    world.set_terrain(GRID, np.full(GRID.shape, GROUND))
    run, recorder, log, _ = sim_run(world, LoopConfig(publish_images=True, startup_timeout=0.05))
    run.startup(lambda: ["coverage node (/search/status publisher)"])
    assert log.texts("warning") == [
        "no usable /search/area within 0.05 s: images show no people until it arrives",
        "starting without coverage node (/search/status publisher): not discovered within 0.05 s"]
    assert recorder.calls == [("static_tf", 0)]
    # with the people placed (and images off) their ground truth goes out after the static frames
    world = make_world(uav_ids=["uav0"])
    world.place_people(ZONES)
    run, recorder, log, _ = sim_run(world, LoopConfig(startup_timeout=0.05))
    run.startup(lambda: [])
    assert recorder.calls == [("static_tf", 0), ("ground_truth", 0)] and log.texts("warning") == []


# --------------------------------------------------------------------------- the loop
def test_lockstep_run_steps_to_max_sim_time_with_captures_acks_and_phase_events():
    steps = PHASE_EVENT_STEPS
    world = make_world(uav_ids=["uav0", "uav1"], capture_interval=[1.0, 2.0], people_walk_speed=1.0)
    world.place_people(ZONES)
    config = LoopConfig(max_sim_time=steps * 0.1, wait_for_coverage_ack=True, lockstep_timeout=30.0)
    run, recorder, log, events = sim_run(world, config)
    run.run()
    dt = world.dt_ns
    assert world.step_count == steps and world.now_ns == steps * dt
    states = [t for name, t in recorder.calls if name == "state"]
    assert states == [k * dt for k in range(steps + 1)]  # step 0, then one per step
    assert [c.t_ns for c in recorder.captures if c.vehicle.uav_id == "uav0"] == [k * w.NS for k in range(1, 51)]
    assert [c.t_ns for c in recorder.captures if c.vehicle.uav_id == "uav1"] == [k * w.NS for k in range(2, 51, 2)]
    # the walking people's ground truth every ground_truth_period (5 s), from the first step on
    truth = [t for name, t in recorder.calls if name == "ground_truth"]
    assert truth == [dt] + [k * 5 * w.NS + dt for k in range(1, 10)]
    counters = world.counters()
    assert counters["uav0"]["setpoint_timeouts"] == 0 and counters["uav1"]["images_acked"] == 25
    assert [name for name, _ in events] == ["started", "phases", "finished"]
    assert events[0][1] == {"uav_ids": ["uav0", "uav1"], "dt": 0.1, "lockstep": True}
    phases = events[1][1]
    assert phases["steps"] == steps and set(phases["wall_s_per_step"]) == {"work", "wait_ack", "wait_setpoints",
                                                                              "wait_detections"}
    assert events[2][1] == {"steps": steps, "counters": counters}
    assert all(mean >= 0.0 for mean in run.phase_means().values())
    assert log.texts("info")[-1].startswith(f"max_sim_time reached: {steps} steps in ")
    assert log.texts("warning") == []


def test_a_silent_controller_times_out_once_and_the_run_goes_on():
    world = make_world(uav_ids=["uav0"])
    config = LoopConfig(max_sim_time=1.0, wait_for_coverage_ack=False, lockstep_timeout=0.05)
    run, recorder, log, events = sim_run(world, config, silent_at=lambda now_ns: now_ns == 5 * world.dt_ns)
    run.run()
    assert world.step_count == 10 and world.counters()["uav0"]["setpoint_timeouts"] == 1
    assert ("lockstep_timeout", {"uav_id": "uav0", "party": "controller"}) in events
    assert log.texts("warning")[0].startswith("lockstep: no /uav0/setpoint/velocity stamped 0.500 s within 0.05 s")


def test_free_running_run_needs_no_setpoints():
    world = make_world(uav_ids=["uav0"], lockstep=False)
    run, recorder, log, events = sim_run(world, LoopConfig(max_sim_time=2.0, wait_for_coverage_ack=False))
    run.run()
    assert world.step_count == 20 and world.counters()["uav0"]["setpoint_timeouts"] == 0
    assert [t for name, t in recorder.calls if name == "state"] == [k * world.dt_ns for k in range(21)]
    assert events[0] == ("started", {"uav_ids": ["uav0"], "dt": 0.1, "lockstep": False})
    assert events[-1][0] == "finished" and events[-1][1]["steps"] == 20
    assert log.texts("info")[-1].startswith("max_sim_time reached: 20 steps in ")
