"""The project's Fast DDS profile: one file, given to a process unless the user chose one."""
from __future__ import annotations

import xml.etree.ElementTree as ET

from sar_common.dds_profile import PROFILE_FILE, PROFILE_VARIABLES, use_profile, with_default_profile

NS = {"dds": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_the_profile_is_set_only_where_none_was_chosen():
    env: dict[str, str] = {}
    assert with_default_profile(env) is True
    assert env == {"FASTRTPS_DEFAULT_PROFILES_FILE": str(PROFILE_FILE)}
    for key in PROFILE_VARIABLES:  # either of the two names is the user's choice
        mine = {key: "/etc/my_profile.xml"}
        assert with_default_profile(mine) is False and mine == {key: "/etc/my_profile.xml"}
    empty = {PROFILE_VARIABLES[0]: ""}
    assert with_default_profile(empty) is True and empty[PROFILE_VARIABLES[0]] == str(PROFILE_FILE)


def test_a_chosen_profile_goes_under_both_names():
    env = {"FASTDDS_DEFAULT_PROFILES_FILE": "/old.xml"}
    use_profile(env, "/run/fastdds_link.xml")
    assert env == {"FASTRTPS_DEFAULT_PROFILES_FILE": "/run/fastdds_link.xml",
                   "FASTDDS_DEFAULT_PROFILES_FILE": "/run/fastdds_link.xml"}
    assert with_default_profile(env) is False  # the chosen one stays


def test_the_installed_profile_has_the_fast_heartbeats_and_large_segments():
    root = ET.parse(PROFILE_FILE).getroot()
    period = root.find(".//dds:data_writer[@is_default_profile='true']/dds:times/dds:heartbeatPeriod", NS)
    assert (int(period.find("dds:sec", NS).text), int(period.find("dds:nanosec", NS).text)) == (0, 100_000_000)
    shm = [t for t in root.iterfind(".//dds:transport_descriptor", NS) if t.find("dds:type", NS).text == "SHM"]
    assert [int(t.find("dds:segment_size", NS).text) for t in shm] == [32 * 1024 * 1024]
    participant = root.find(".//dds:participant[@is_default_profile='true']", NS)
    used = [e.text for e in participant.iterfind(".//dds:userTransports/dds:transport_id", NS)]
    assert used == ["sar_shm", "sar_udp"]
