"""The rig's Fast DDS transports on one host (``bringup.transport_env``): the loopback UDP profile by default,
rmw_fastrtps' own shared memory + UDP on request, and a user's own discovery settings left alone."""
from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest
from ehas_bringup.bringup import (LOCAL_ANNOUNCEMENT_PERIOD, LOCAL_HEARTBEAT_PERIOD, BringupError, DEFAULT_TRANSPORT,
                                  TRANSPORTS, local_udp_profile, transport_env)

NS = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def test_udp_writes_a_loopback_profile_and_points_the_nodes_at_it(tmp_path):
    env = transport_env({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_DOMAIN_ID': '7'}, 'udp', tmp_path)
    assert DEFAULT_TRANSPORT == 'udp' and set(TRANSPORTS) == {'udp', 'shm'}
    profile = tmp_path / 'fastdds_local.xml'
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(profile)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SYSTEM_DEFAULT'     # rmw_fastrtps takes the profile as it is
    assert env['ROS_DOMAIN_ID'] == '7' and env['RMW_IMPLEMENTATION'] == 'rmw_fastrtps_cpp'
    root = ET.fromstring(profile.read_text())
    assert profile.read_text() == local_udp_profile()
    kinds = [t.text for t in root.findall('.//f:transport_descriptor/f:type', NS)]
    assert kinds == ['UDPv4']                                              # no shared memory
    assert root.find('.//f:useBuiltinTransports', NS).text == 'false'
    assert [a.text for a in root.findall('.//f:interfaceWhiteList/f:address', NS)] == ['127.0.0.1']
    assert [a.text for a in root.findall('.//f:initialPeersList//f:address', NS)] == ['127.0.0.1']
    announce = root.find('.//f:discovery_config/f:leaseAnnouncement', NS)    # tools find every rig node quickly
    assert int(announce.find('f:sec', NS).text) + 1e-9 * int(announce.find('f:nanosec', NS).text) == \
        LOCAL_ANNOUNCEMENT_PERIOD
    # the default data writer's heartbeat: a reliable reader acknowledges a writer's last sample that soon
    writer = root.find("f:data_writer[@is_default_profile='true']", NS)
    beat = writer.find('f:times/f:heartbeatPeriod', NS)
    assert int(beat.find('f:sec', NS).text) + 1e-9 * int(beat.find('f:nanosec', NS).text) == \
        pytest.approx(LOCAL_HEARTBEAT_PERIOD, abs=1e-12)


@pytest.mark.parametrize('env', [
    {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'},                                    # shm asked
    {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'},                                       # the user's own range
    {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'FASTRTPS_DEFAULT_PROFILES_FILE': '/x.xml'},  # own profile
    {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_STATIC_PEERS': '10.0.0.2'},
])
def test_shm_or_a_users_own_discovery_settings_are_left_alone(tmp_path, env):
    transport = 'shm' if len(env) == 1 and env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST' else 'udp'
    assert transport_env(dict(env), transport, tmp_path) == env
    assert not (tmp_path / 'fastdds_local.xml').exists()


def test_an_unknown_transport_is_refused(tmp_path):
    with pytest.raises(BringupError, match="transport 'tcp'; valid choices are"):
        transport_env({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}, 'tcp', tmp_path)
