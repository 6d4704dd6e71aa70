"""The Fast DDS profile of a host joined to the others by a radio link (no rclpy import).

``run_mission --peer ADDR`` writes it into the run folder and gives it to every node
(``FASTRTPS_DEFAULT_PROFILES_FILE``). What it sets and why (docs/ARCHITECTURE.md, "Ground
and aircraft on separate hosts"):

- UDPv4 between hosts, with 4 MB socket buffers (the kernel's default, about 200 kB,
  overflows when a node falls behind a burst, and a sample dropped out of a keep-last
  history can no longer be repaired); shared memory (32 MB segments, as the one-host
  profile) only between the nodes of one host: Fast DDS uses it only for participants of
  the same host, and a cut veth between two network namespaces of one machine stops
  their traffic (tests/twohost), so it never joins two hosts behind the link's back;
- unicast discovery: the other hosts' addresses (``--peer``) and this host's loopback are
  the initial peers, each with a range of participant ids wide enough for every node of a
  host (multicast is often unavailable on radio links);
- a participant lease of ``lease_s``: a cut link is noticed within it, and once the link
  is back the peers are rediscovered within ``announcement_s``; reliable transient-local
  writers (captures) then deliver what the cut held back;
- writer heartbeats every 0.1 s (as the single-host profile): a lost sample is repaired
  within a tenth of a second.
"""
from __future__ import annotations

import ipaddress
from pathlib import Path
from xml.sax.saxutils import escape

DEFAULT_LEASE_S = 4.0           # [s] participant lease: a cut longer than this drops the peers
DEFAULT_ANNOUNCEMENT_S = 1.0    # [s] participant announcements: rediscovery after a cut
DEFAULT_PARTICIPANTS_PER_HOST = 32  # participant ids probed at each peer address (nodes + tools)
HEARTBEAT_NS = 100_000_000      # [ns] writer heartbeat period
SOCKET_BUFFER_BYTES = 4 * 1024 * 1024  # UDP send/receive buffers (capped by net.core.[rw]mem_max)
SHM_SEGMENT_BYTES = 32 * 1024 * 1024   # shared-memory segment of each participant (same host only)


class LinkProfileError(ValueError):
    """A peer address or a timing of the link profile is unusable."""


def peer_addresses(peers: list[str]) -> list[str]:
    """The peers as IPv4 address strings; a clear error for anything else."""
    out = []
    for peer in peers:
        try:
            address = ipaddress.ip_address(peer.strip())
        except ValueError as exc:
            raise LinkProfileError(f"--peer {peer!r}: not an IPv4 address (host names are not resolved "
                                   "here: give the other host's address on the link)") from exc
        if address.version != 4:
            raise LinkProfileError(f"--peer {peer!r}: only IPv4 peers are supported (the profile's transport is UDPv4)")
        if str(address) not in out:
            out.append(str(address))
    if not out:
        raise LinkProfileError("the link profile needs at least one --peer address")
    return out


def _duration(seconds: float) -> str:
    whole = int(seconds)
    return f"<sec>{whole}</sec><nanosec>{int(round((seconds - whole) * 1e9))}</nanosec>"


def link_profile_xml(peers: list[str], lease_s: float = DEFAULT_LEASE_S,
                     announcement_s: float = DEFAULT_ANNOUNCEMENT_S,
                     participants_per_host: int = DEFAULT_PARTICIPANTS_PER_HOST) -> str:
    """The profile's XML text for a host whose link peers are ``peers`` (IPv4 addresses)."""
    addresses = peer_addresses(peers)
    if not 0.0 < announcement_s < lease_s:
        raise LinkProfileError(f"the announcement period ({announcement_s} s) must be positive and shorter "
                               f"than the lease ({lease_s} s)")
    if not 1 <= participants_per_host <= 120:
        raise LinkProfileError(f"participants_per_host must be in [1, 120], got {participants_per_host}")
    locators = "\n".join(
        f"            <locator><udpv4><address>{escape(a)}</address></udpv4></locator>"
        for a in ["127.0.0.1"] + addresses)
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<!-- Written by run_mission for a host on the radio link (sar_mission.link_profile):
     UDPv4 between hosts (shared memory within this one), unicast discovery of the peers {', '.join(addresses)}, lease {lease_s} s. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>sar_host_shm</transport_id>
        <type>SHM</type>
        <segment_size>{SHM_SEGMENT_BYTES}</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>sar_link_udp</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>{SOCKET_BUFFER_BYTES}</sendBufferSize>
        <receiveBufferSize>{SOCKET_BUFFER_BYTES}</receiveBufferSize>
        <maxInitialPeersRange>{participants_per_host}</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="sar_link_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseDuration>{_duration(lease_s)}</leaseDuration>
            <leaseAnnouncement>{_duration(announcement_s)}</leaseAnnouncement>
          </discovery_config>
          <initialPeersList>
{locators}
          </initialPeersList>
        </builtin>
        <userTransports>
          <transport_id>sar_host_shm</transport_id>
          <transport_id>sar_link_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
    <data_writer profile_name="sar_link_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>{HEARTBEAT_NS}</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
"""


def write_link_profile(path: Path, peers: list[str], **timing: float) -> Path:
    """Write :func:`link_profile_xml` to ``path``; returns it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(link_profile_xml(peers, **timing), encoding="utf-8")
    return path
