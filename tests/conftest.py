"""Suite-wide set-up: each pytest-xdist worker runs in a network namespace of its own.

The tests start real nodes over DDS and real MAVLink peers on UDP ports, each on a
ROS_DOMAIN_ID of its own (the fixtures below) and ports picked by hand, so that the tests
of one process never meet. Run in
parallel (``scripts/test.sh`` uses ``-n 3 --dist loadfile``), two workers could pick the
same domain or port. A worker in its own network namespace (with only its loopback) shares
no UDP, TCP or DDS traffic with the other: measured here, Fast DDS participants in two
namespaces of one host do not discover each other, shared-memory transport included. The
two-host tests make their own namespaces inside the worker's, as they do outside one.

The ``ros_domain`` fixture hands each test a ROS_DOMAIN_ID of its own (``new_ros_domain``
one more for module fixtures and tests that need several), so that a node a previous test
left behind in the same worker cannot reach the next test's. ``context`` is an rclpy context
on such a domain, ``new_ros_context`` makes as many as a test needs.

Every participant of the suite runs with the project's Fast DDS profile (as the harness's
nodes do; ``sar_common.dds_profile``) unless the caller's environment names one.

Needs root (CI and the development machines run as root). Without it, a parallel run stops
at once with the reason; ``-n 0`` (or a plain ``python -m pytest``) runs serially as before.
"""
from __future__ import annotations

import ctypes
import os
import subprocess

import pytest

CLONE_NEWNET = 0x40000000


def _own_network_namespace(worker: str) -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.unshare(CLONE_NEWNET) != 0:
        errno = ctypes.get_errno()
        raise pytest.UsageError(
            f"pytest-xdist worker {worker}: cannot make its own network namespace ({os.strerror(errno)}); "
            "the parallel suite needs root (or run it serially with -n 0)")
    # the namespace starts with its loopback down: DDS and MAVLink on 127.0.0.1 need it up
    subprocess.run(["ip", "link", "set", "lo", "up"], check=True)


FIRST_DOMAIN, LAST_DOMAIN = 1, 232  # Fast DDS's port formula ends at domain 232
_next_domain = [FIRST_DOMAIN]


def _allocate_domain() -> int:
    domain = _next_domain[0]
    _next_domain[0] = domain + 1 if domain < LAST_DOMAIN else FIRST_DOMAIN
    return domain


@pytest.fixture
def ros_domain() -> int:
    """A ROS domain id no other test of this process has had (they cycle after 232)."""
    return _allocate_domain()


@pytest.fixture(scope="session")
def new_ros_domain():
    """For module fixtures and tests that need several: call it for each new domain id."""
    return _allocate_domain


@pytest.fixture
def new_ros_context(new_ros_domain):
    """make() -> (an rclpy context initialised on a new domain, that domain id), for nodes
    created in the test process; each context made is shut down after the test."""
    import rclpy  # here, not at the top: most test files never start ROS
    from rclpy.context import Context

    contexts = []

    def make() -> tuple[Context, int]:
        domain_id = new_ros_domain()
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain_id)
        contexts.append(ctx)
        return ctx, domain_id

    yield make
    for ctx in contexts:
        if ctx.ok():  # a test may have shut its context down itself
            rclpy.shutdown(context=ctx)


@pytest.fixture
def context(new_ros_context):
    """One rclpy context on the test's own domain, for nodes created in this process."""
    return new_ros_context()[0]


def pytest_configure(config: pytest.Config) -> None:
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker:
        _own_network_namespace(worker)
    # Every participant of the suite (this process's and the nodes it starts) gets the Fast
    # DDS profile the harness gives its nodes, unless the caller chose one: its 0.5 s
    # announcements spare the tests' late starters the default's 0-3 s discovery waits.
    from sar_common.dds_profile import with_default_profile

    with_default_profile(os.environ)


def _time_budget(item: pytest.Item, default: float) -> float:
    marker = item.get_closest_marker("timeout")
    return float(marker.args[0]) if marker is not None and marker.args else default


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Test files with slow tests first, those with the largest declared time budgets (their
    tests' timeouts) first among them; the rest in collection order. The parallel workers then
    take the long files at the start, so the suite does not end waiting on one of them."""
    default = float(config.getoption("timeout", 300.0) or 300.0)
    budget: dict[object, float] = {}
    for item in items:
        if item.get_closest_marker("slow") is not None:
            budget.setdefault(item.path, 0.0)
    for item in items:
        if item.path in budget:
            budget[item.path] += _time_budget(item, default)
    # stable: the order within a file stays
    items.sort(key=lambda item: (item.path not in budget, -budget.get(item.path, 0.0)))
