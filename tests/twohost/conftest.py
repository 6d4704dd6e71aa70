"""Fixtures of the two-host tests: namespace hosts made for a test and deleted however it ends."""
from __future__ import annotations

import os
import subprocess

import pytest

from netns_testlib import make_lone_host, make_network


def _run_suffix(n: int, digits: int = 3) -> str:
    """``n`` (this process's pid) in base 36, its last ``digits`` digits."""
    alphabet = "0123456789abcdefghijklmnopqrstuvwxyz"
    return "".join(alphabet[(n // 36 ** k) % 36] for k in reversed(range(digits)))


# Namespace names are global to the machine: two suites run at once (two clones' CI) must
# not make, cut or delete each other's hosts. The suffix keeps interface names <= 15 chars.
RUN = _run_suffix(os.getpid())


@pytest.fixture
def network(request):
    """make_network(tag, hosts, net), deleted again however the test ends; every name gets
    this process's suffix."""
    made = []

    def make(tag: str | None, hosts: list[str], net: int):
        """tag None: one lone host (its only name in ``hosts``)."""
        made.append(make_lone_host(hosts[0] + RUN) if tag is None else make_network(tag + RUN, hosts, net))
        return made[-1]

    yield make
    for net in made:
        net.close()
    leftovers = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert not any(ns in leftovers for n in made for ns in n.namespaces)
