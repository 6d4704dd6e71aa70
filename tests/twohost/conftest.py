"""Fixtures of the two-host tests: namespace hosts made for a test and deleted however it ends."""
from __future__ import annotations

import subprocess

import pytest

from netns_testlib import make_lone_host, make_network


@pytest.fixture
def network(request):
    """make_network(tag, hosts, net), deleted again however the test ends."""
    made = []

    def make(tag: str | None, hosts: list[str], net: int):
        """tag None: one lone host (its only name in ``hosts``)."""
        made.append(make_lone_host(hosts[0]) if tag is None else make_network(tag, hosts, net))
        return made[-1]

    yield make
    for net in made:
        net.close()
    leftovers = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert not any(ns in leftovers for n in made for ns in n.namespaces)
