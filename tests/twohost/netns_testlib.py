"""Hosts for the two-host tests: network namespaces joined by veth pairs (needs root).

Each host is a namespace with its own loopback and one or more veth ends; no shared
memory crosses (the link profile is UDP only) and no loopback joins two of them. With
two hosts a single veth pair joins them; with more, a bridge namespace joins one veth per
host, and cutting a host's link (``ip link set ... down``) cuts only that host.
"""
from __future__ import annotations

import os
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from wait_testlib import scaled

SUBNET = "10.213.{net}.{host}"


def ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=30)


@dataclass
class Host:
    name: str          # namespace name
    address: str       # its address on the link
    link: str          # its veth end (inside the namespace)

    def exec_prefix(self) -> list[str]:
        return ["ip", "netns", "exec", self.name]

    def link_down(self) -> None:
        ip("-n", self.name, "link", "set", self.link, "down")

    def link_up(self) -> None:
        ip("-n", self.name, "link", "set", self.link, "up")

    def link_bytes(self) -> tuple[int, int]:
        """(rx, tx) bytes through this host's link end."""
        base = Path("/sys/class/net") / self.link / "statistics"
        out = subprocess.run(["ip", "netns", "exec", self.name, "cat", str(base / "rx_bytes"), str(base / "tx_bytes")],
                             check=True, capture_output=True, text=True, timeout=30).stdout.split()
        return int(out[0]), int(out[1])


@dataclass
class Network:
    tag: str
    hosts: list[Host] = field(default_factory=list)
    namespaces: list[str] = field(default_factory=list)

    def close(self) -> None:
        """Delete every namespace made (their veths go with them); never raises."""
        for ns in reversed(self.namespaces):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=30)
        self.namespaces.clear()


def make_network(tag: str, host_names: list[str], net: int) -> Network:
    """Namespaces ``<tag><name>`` on 10.213.<net>.0/24 (host i at .i+1), multicast off on
    every link (discovery must come from the unicast peers). Two hosts: one veth pair;
    more: a bridge in namespace ``<tag>br``. The caller must :meth:`Network.close` it."""
    if os.geteuid() != 0:
        raise PermissionError("network namespaces need root (CI runs the tests as root)")
    network = Network(tag)
    try:
        for ns in [f"{tag}{n}" for n in host_names]:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=30)  # a leftover of a killed run
            ip("netns", "add", ns)
            network.namespaces.append(ns)
            ip("-n", ns, "link", "set", "lo", "up")
        if len(host_names) == 2:
            a, b = (f"{tag}{n}" for n in host_names)
            ip("link", "add", f"{tag}v0", "netns", a, "type", "veth", "peer", "name", f"{tag}v1", "netns", b)
            ends = [(a, f"{tag}v0"), (b, f"{tag}v1")]
        else:
            br = f"{tag}br"
            subprocess.run(["ip", "netns", "del", br], capture_output=True, timeout=30)
            ip("netns", "add", br)
            network.namespaces.insert(0, br)
            ip("-n", br, "link", "add", "br0", "type", "bridge")
            ip("-n", br, "link", "set", "br0", "up")
            ends = []
            for i, n in enumerate(host_names):
                ns = f"{tag}{n}"
                ip("link", "add", f"{tag}h{i}", "netns", ns, "type", "veth", "peer", "name", f"{tag}p{i}", "netns", br)
                ip("-n", br, "link", "set", f"{tag}p{i}", "master", "br0")
                ip("-n", br, "link", "set", f"{tag}p{i}", "up")
                ends.append((ns, f"{tag}h{i}"))
        for i, (ns, dev) in enumerate(ends):
            address = SUBNET.format(net=net, host=i + 1)
            ip("-n", ns, "addr", "add", f"{address}/24", "dev", dev)
            ip("-n", ns, "link", "set", dev, "multicast", "off")
            ip("-n", ns, "link", "set", dev, "up")
            network.hosts.append(Host(ns, address, dev))
        _wait_links_up(network)
    except Exception:
        network.close()
        raise
    return network


def make_lone_host(name: str) -> Network:
    """One namespace with only its loopback: a host alone, out of reach of any other DDS
    traffic on the machine (the other engineers' and CI's runs). The caller must close it."""
    if os.geteuid() != 0:
        raise PermissionError("network namespaces need root (CI runs the tests as root)")
    network = Network(name)
    subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=30)
    ip("netns", "add", name)
    network.namespaces.append(name)
    try:
        ip("-n", name, "link", "set", "lo", "up")
    except Exception:
        network.close()
        raise
    network.hosts.append(Host(name, "127.0.0.1", "lo"))
    return network


def _wait_links_up(network: Network, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + scaled(timeout)
    for host in network.hosts:
        while True:
            state = subprocess.run(["ip", "-n", host.name, "-o", "link", "show", host.link],
                                   capture_output=True, text=True, timeout=30).stdout
            if "LOWER_UP" in state or time.monotonic() > deadline:
                break
            time.sleep(0.1)
