"""The waits of sim_uav (no rclpy here: it spins the node's
:class:`sim_uav.fast_wait.SubscriptionWaiter`): at startup for the terrain and the peers;
in a lockstep step for the coverage node's acknowledgements of the captures, for every
controller's setpoint, for the detectors' answers to the last images, and the pace while the ground is unreachable
(:class:`sim_uav.loop.GroundLink`); free-running, the real-time pace. Every wait of a step
is bounded by ``timeout`` wall seconds; what timed out is counted, logged (the first few,
then every 100th) and, once, sent to ``/mission/events``. The setpoints come in here too
(:meth:`LockstepWaits.take_setpoint`): one flown answers its vehicle's setpoint wait.
"""
from __future__ import annotations

import time
from typing import Any, Callable

from sar_common import names
from sar_common.rate_limit import should_log
from sim_uav.loop import GroundLink, Pace, setpoint_report
from sim_uav.world import ACCEPTED, NS, SimVehicle, SimWorld


class LockstepWaits:
    def __init__(self, world: SimWorld, waiter: Any, link: GroundLink, timeout: float, log: Any,
                 event: Callable[..., None], event_readers: Callable[[], int] = lambda: 0) -> None:
        self.world, self.waiter, self.link, self.timeout = world, waiter, link, timeout
        self.log = log            # an rclpy logger (warning, error, info)
        self.event = event        # (event name, **fields) to /mission/events
        self.event_readers = event_readers  # readers matched to /mission/events now
        self.event_readers_at_loss = 0      # ... when the ground link was last lost (the ground's among them)
        # [monotonic s] per UAV id, the last setpoint that answered a step (free-running decay)
        self.answered_wall = {v.uav_id: 0.0 for v in world.vehicles}
        self.detection_wait_s = 0.0  # [wall s] spent in wait_for_detection, summed

    def setpoint_answered(self, v: SimVehicle) -> None:
        self.answered_wall[v.uav_id] = time.monotonic()

    def take_setpoint(self, v: SimVehicle, stamp_ns: int, vx: float, vy: float, vz: float, yaw_rate: float,
                      frame_id: str) -> None:
        """A setpoint came for ``v``: the world judges it; what is flown answers ``v``'s turn and
        a rejection is logged (:func:`sim_uav.loop.setpoint_report`)."""
        outcome = self.world.accept_setpoint(v, stamp_ns, vx, vy, vz, yaw_rate, frame_id)
        if outcome is ACCEPTED:  # the lockstep's hot path: nothing more to judge
            self.setpoint_answered(v)
            return
        answered, error = setpoint_report(outcome, v, stamp_ns, self.world.now_ns, frame_id)
        if answered:
            self.setpoint_answered(v)
        if error is not None:
            self.log.error(error)

    def spin_until(self, wall: float) -> None:
        while (remaining := wall - time.monotonic()) > 0.0:
            self.waiter.spin_once(remaining)

    def status_heard(self, images: dict[str, int]) -> None:
        """A ``/search/status`` came with ``images`` acknowledged per UAV id (unknown ids are
        ignored); a lost ground link is restored by it."""
        if self.link.heard(time.monotonic()):
            self.log.warning(f"ground link restored at t={self.world.now_ns / NS:.3f} s: waiting for the "
                             "coverage acknowledgements again (the held captures included)")
            self.event("ground_link_restored", captures_sent={v.uav_id: v.captures_sent for v in self.world.vehicles},
                       acknowledged=images)
        for uav_id, acked in images.items():
            v = self.world.by_id.get(uav_id)
            if v is not None:
                v.images_acked = acked

    def wait_for_terrain(self) -> None:
        """For ever (nothing can fly without it), reminding every 10 s."""
        last_log = time.monotonic()
        while not self.world.has_terrain:
            self.waiter.spin_once(0.5)
            if time.monotonic() - last_log > 10.0:
                last_log = time.monotonic()
                self.log.info(f"still waiting for {names.TERRAIN_ELEVATION} (latched RasterField)")

    def spin_while(self, condition: Callable[[], bool], timeout: float) -> bool:
        """Spin while ``condition()`` holds, at most ``timeout`` wall seconds; whether it still holds."""
        deadline = time.monotonic() + timeout
        while condition() and time.monotonic() < deadline:
            self.waiter.spin_once(min(0.5, max(deadline - time.monotonic(), 0.0)))
        return condition()

    def wait_for_peers(self, missing: Callable[[], list[str]], timeout: float, settle: float) -> list[str]:
        """Until ``missing()`` is empty (then ``settle`` more wall seconds, for discovery to finish
        the other way too) or ``timeout``; the parties still missing."""
        deadline = time.monotonic() + timeout
        while True:
            absent = missing()
            if not absent:
                self.spin_until(time.monotonic() + settle)
                return []
            if time.monotonic() >= deadline:
                return absent
            self.waiter.spin_once(0.05)

    def pace(self, pace: Pace) -> None:
        """Spin until the wall time ``pace`` allows for the current simulated time."""
        target = pace.wall_target(time.monotonic(), self.world.now_ns)
        if target is not None:
            self.spin_until(target)

    def pace_free(self, pace: Pace) -> None:
        """Free-running mode: keep the pace, take in the latest setpoints, brake towards hover
        a UAV whose controller has been silent for ``timeout``."""
        self.pace(pace)
        while self.waiter.drain():
            pass
        now = time.monotonic()
        for v in self.world.vehicles:
            if now - self.answered_wall[v.uav_id] > self.timeout:
                self.world.decay_held(v)

    def wait_for_acks(self, due: list[SimVehicle]) -> None:
        if self.link.lost:
            return  # the captures wait in their writers' history; the local lockstep goes on
        deadline = time.monotonic() + self.timeout
        t = self.world.now_ns / NS
        while True:
            missing = [v for v in due if v.images_acked < v.captures_sent]
            if not missing:
                return
            now = time.monotonic()
            if self.link.check_lost(now, self.world.now_ns):
                self.event_readers_at_loss = self.event_readers()  # before the lease drops the ground's
                self.log.warning(
                    f"ground link lost at t={t:.3f} s: no {names.SEARCH_STATUS} for "
                    f"{self.link.silence(now):.1f} s; going on in lockstep with the onboard controllers, "
                    "the captures are held for the ground")
                self.event("ground_link_lost", unacknowledged={v.uav_id: v.captures_sent - v.images_acked
                                                                for v in self.world.vehicles})
                return
            remaining = deadline - now
            if remaining <= 0.0:
                for v in missing:
                    v.ack_timeouts += 1
                    if should_log(v.ack_timeouts):
                        self.log.warning(
                            f"lockstep: coverage node did not acknowledge {v.uav_id}'s image #{v.captures_sent} "
                            f"(status reports {v.images_acked}) within {self.timeout} s at t={t:.3f} s "
                            f"(timeout #{v.ack_timeouts}); going on")
                return
            self.waiter.spin_once(min(remaining, 0.25) if self.link.timeout > 0.0 else remaining)

    def unacknowledged(self) -> dict[str, int]:
        """Per UAV, the captures sent that the ground has not acknowledged (only those with any)."""
        return {v.uav_id: v.captures_sent - v.images_acked for v in self.world.vehicles
                if v.images_acked < v.captures_sent}

    def wait_for_ground_at_end(self, timeout: float) -> dict[str, int]:
        """At the end of a mission split over hosts: until the ground has acknowledged every
        capture sent (those held through a link cut included, which reach it only while their
        writers live), at most ``timeout`` wall seconds; what is still unacknowledged."""
        missing = self.unacknowledged()
        if not missing or timeout <= 0.0:
            return missing
        lost = " (the ground link is lost)" if self.link.lost else ""
        self.log.warning(f"mission over at t={self.world.now_ns / NS:.3f} s with captures the ground has not "
                         f"acknowledged{lost}: {missing}; waiting up to {timeout:g} s for it")
        deadline = time.monotonic() + timeout
        while missing:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                self.log.error(f"the ground did not acknowledge {missing} capture(s) within {timeout:g} s "
                               "(they are in the onboard recording)")
                self.event("ground_unacknowledged_at_end", unacknowledged=missing)
                return missing
            self.waiter.spin_once(min(remaining, 0.25))
            missing = self.unacknowledged()
        self.log.info("the ground acknowledged every capture")
        # the coverage node is back; the ground's other readers (its recorder) of what the
        # simulator still publishes, its end, may be rediscovered a moment later
        readers_short = self.spin_while(lambda: self.event_readers() < self.event_readers_at_loss,
                                        max(deadline - time.monotonic(), 0.0))
        if readers_short:
            self.log.warning(f"only {self.event_readers()} of the {self.event_readers_at_loss} readers of "
                             f"{names.MISSION_EVENTS} before the link was lost are back")
        return missing

    def pace_without_ground(self) -> None:
        """While the ground is unreachable, simulated time runs at ``ground_link_loss_real_time_factor``
        times the wall clock (the lockstep alone would run it far faster than a flight)."""
        target = self.link.pace_target(time.monotonic(), self.world.now_ns)
        if target is None:
            return
        while self.link.lost:
            remaining = target - time.monotonic()
            if remaining <= 0.0:
                return
            self.waiter.spin_once(min(remaining, 0.1))

    @staticmethod
    def detection_heard(v: SimVehicle, image_stamp_ns: int) -> None:
        """``v``'s detector answered the image stamped ``image_stamp_ns``."""
        v.images_detected += 1
        v.detected_image_ns = max(v.detected_image_ns, image_stamp_ns)

    def wait_for_detection(self, v: SimVehicle) -> None:
        """Before ``v``'s next image: until its detector answered the last image (by stamp, so
        an image it never answers costs one timeout, not one per image after it), at most
        ``timeout`` wall seconds; a timeout is counted, logged and, the first, an event."""
        if v.detected_image_ns >= v.last_image_ns:
            return
        start = time.monotonic()
        deadline = start + self.timeout
        try:
            while v.detected_image_ns < v.last_image_ns:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    v.detection_timeouts += 1
                    if should_log(v.detection_timeouts):
                        self.log.warning(
                            f"lockstep: {v.uav_id}'s detector did not answer the image stamped "
                            f"{v.last_image_ns / NS:.3f} s within {self.timeout} s (timeout #{v.detection_timeouts}); "
                            "going on")
                    if v.detection_timeouts == 1:
                        self.event("lockstep_timeout", uav_id=v.uav_id, party="detector")
                    return
                self.waiter.spin_once(remaining)
        finally:
            self.detection_wait_s += time.monotonic() - start

    def wait_for_setpoints(self) -> None:
        deadline = time.monotonic() + self.timeout
        now_ns = self.world.now_ns
        while True:
            missing = [v for v in self.world.vehicles if v.answered_ns != now_ns]
            if not missing:
                return
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                for v in missing:
                    self.world.miss_setpoint(v)
                    if should_log(v.setpoint_timeouts):
                        self.log.warning(
                            f"lockstep: no {names.uav_topic(v.uav_id, names.SETPOINT)} stamped "
                            f"{now_ns / NS:.3f} s within {self.timeout} s (timeout #{v.setpoint_timeouts}); "
                            f"{v.uav_id} brakes towards hover")
                    if v.setpoint_timeouts == 1:
                        self.event("lockstep_timeout", uav_id=v.uav_id, party="controller")
                return
            self.waiter.spin_once(remaining)
