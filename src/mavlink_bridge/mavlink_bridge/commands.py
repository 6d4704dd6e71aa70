"""The operator's services of the MAVLink bridge as plain calls (no rclpy): arm / disarm,
take-off, land, hold, return and engage, each answering the service's (success, message)."""
from __future__ import annotations

from typing import Any, Callable

from mavlink_bridge.bridge_state import command_reply
from mavlink_bridge.dialect import Mode

Reply = tuple[bool, str]   # a std_srvs SetBool / Trigger response's (success, message)


class OperatorCommands:
    """The operator's commands on ``session``; ``engage`` runs the launch sequence
    (a :class:`mavlink_bridge.engage_driver.EngageDriver`)."""

    def __init__(self, session: Any, engage: Any) -> None:
        self._session = session
        self._engage = engage

    def arm(self, on: bool) -> Reply:
        """Arm (``on``) or disarm."""
        return command_reply(self._session.arm() if on else self._session.disarm(), "arm")

    def takeoff(self) -> Reply:
        return self._engage.takeoff()

    def land(self) -> Reply:
        return self._ending("land", lambda: self._session.land())

    def hold(self) -> Reply:
        return self._ending("hold", lambda: self._session.set_mode(Mode.HOLD))

    def return_to_launch(self) -> Reply:
        return self._ending("return", lambda: self._session.return_to_launch())

    def engage(self) -> Reply:
        """Enter offboard now (the stack must be streaming setpoints already)."""
        ok = self._session.start_offboard()
        return ok, "in offboard" if ok else "could not enter offboard (is the stack sending setpoints?)"

    def _ending(self, what: str, command: Callable[[], Any]) -> Reply:
        """land / hold / return: the operator's command ends any launch sequence first."""
        self._engage.abort(f"{what} commanded")
        return command_reply(command(), what)
