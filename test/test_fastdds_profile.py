"""The graph's Fast DDS profile and its variants (twolink_ros.fastdds): which one a process
gets for each discovery setting, that each variant adds only what it says, and, in a
process started as the graph starts its nodes, that Fast DDS runs on UDP on 127.0.0.1
alone: no shared-memory transport (whose kill -9 stalls the profile's comment records)."""
import subprocess
import sys
import xml.etree.ElementTree as ElementTree

import pytest

from twolink_ros.fastdds import LOCALHOST_ONLY_VARIABLE
from twolink_ros.fastdds import LOOPBACK_DISCOVERY
from twolink_ros.fastdds import LOOPBACK_TRANSPORT
from twolink_ros.fastdds import PROFILE_VARIABLES
from twolink_ros.fastdds import RANGE_VARIABLE
from twolink_ros.fastdds import composed_profile_file
from twolink_ros.fastdds import graph_profile_file
from twolink_ros.fastdds import loopback_profile_file
from twolink_ros.fastdds import use_graph_profile
from twolink_runner.processes import graph_env
from twolink_runner.processes import set_discovery

PROFILE = PROFILE_VARIABLES[0]
NS = '{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}'


def read(path):
    with open(path) as f:
        return f.read()


def test_the_profile_runs_udp_alone_and_the_loopback_variant_adds_only_loopback():
    plain = ElementTree.parse(graph_profile_file()).getroot()
    rtps = plain.find(f'{NS}participant/{NS}rtps')
    assert rtps.findtext(f'{NS}useBuiltinTransports') == 'false'
    transports = plain.findall(f'{NS}transport_descriptors/{NS}transport_descriptor')
    assert [t.findtext(f'{NS}type') for t in transports] == ['UDPv4']
    loopback = loopback_profile_file()
    text = read(loopback)
    assert LOOPBACK_TRANSPORT in text and LOOPBACK_DISCOVERY in text
    assert text.replace(LOOPBACK_TRANSPORT, '').replace(LOOPBACK_DISCOVERY, '').split() == \
        read(graph_profile_file()).split()
    root = ElementTree.parse(loopback).getroot()            # well formed, and where meant
    udp = root.find(f'{NS}transport_descriptors/{NS}transport_descriptor')
    assert udp.findtext(f'{NS}interfaceWhiteList/{NS}address') == '127.0.0.1'
    peers = root.find(f'{NS}participant/{NS}rtps/{NS}builtin/{NS}initialPeersList')
    assert peers.findtext(f'{NS}locator/{NS}udpv4/{NS}address') == '127.0.0.1'
    assert loopback_profile_file() == loopback              # one file for every process
    ElementTree.parse(composed_profile_file(loopback))


def test_each_discovery_setting_gets_its_profile():
    loopback = loopback_profile_file()
    # LOCALHOST: the loopback variant, and SUBNET for rmw (its LOCALHOST adds shared memory)
    env = {RANGE_VARIABLE: 'LOCALHOST'}
    assert use_graph_profile(env) and env == {RANGE_VARIABLE: 'SUBNET', PROFILE: loopback}
    child = dict(env)                       # a process it starts keeps it, composed or not
    assert use_graph_profile(child) and child == env
    assert use_graph_profile(child, composed=True)
    assert child[PROFILE] == composed_profile_file(loopback)
    assert use_graph_profile(child) and child == env        # and back to one node
    env = {LOCALHOST_ONLY_VARIABLE: '1'}                    # ROS's older switch
    assert use_graph_profile(env) and env == {RANGE_VARIABLE: 'SUBNET', PROFILE: loopback}
    # the subnet, asked or rmw's default: the profile as installed
    for asked in ({RANGE_VARIABLE: 'SUBNET'}, {}):
        env = dict(asked)
        assert use_graph_profile(env) and env == {**asked, PROFILE: graph_profile_file()}
    env = {RANGE_VARIABLE: 'SUBNET', PROFILE: loopback}     # --network in a loopback child
    assert use_graph_profile(env, localhost=False)
    assert env == {RANGE_VARIABLE: 'SUBNET', PROFILE: graph_profile_file()}
    # a profile of the user's own: nothing changes, the range neither
    mine = {RANGE_VARIABLE: 'LOCALHOST', PROFILE: '/home/me/my_profile.xml'}
    env = dict(mine)
    assert not use_graph_profile(env) and env == mine


def test_the_runner_keeps_the_graph_on_this_host_unless_told_network():
    env = {}
    set_discovery(env)
    assert env == {RANGE_VARIABLE: 'SUBNET', PROFILE: loopback_profile_file()}
    set_discovery(env, localhost=False, static_peers='hostb')
    assert env == {RANGE_VARIABLE: 'SUBNET', PROFILE: graph_profile_file(),
                   'ROS_STATIC_PEERS': 'hostb'}
    env = {RANGE_VARIABLE: 'SUBNET'}                        # the user chose the subnet
    set_discovery(env)
    assert env == {RANGE_VARIABLE: 'SUBNET', PROFILE: graph_profile_file()}


#: a participant's threads and the local addresses of its UDP sockets, from /proc
PROBE = r'''
import os, rclpy
rclpy.init()
node = rclpy.create_node('profile_probe')
node.create_publisher(__import__('std_msgs.msg').msg.Float64, 't', 10)
threads = {open(f'/proc/self/task/{t}/comm').read().strip() for t in os.listdir('/proc/self/task')}
inodes = set()
for fd in os.listdir('/proc/self/fd'):
    try:
        link = os.readlink(f'/proc/self/fd/{fd}')
    except OSError:
        continue
    if link.startswith('socket:['):
        inodes.add(link[8:-1])
addresses = set()
for line in open('/proc/self/net/udp').read().splitlines()[1:]:
    fields = line.split()
    if fields[9] in inodes:
        ip = fields[1].split(':')[0]
        addresses.add('.'.join(str(int(ip[i:i + 2], 16)) for i in (6, 4, 2, 0)))
print(sorted(t for t in threads if t.startswith('dds.')), sorted(addresses))
'''


@pytest.mark.ros
def test_a_graph_process_has_no_shared_memory_and_listens_on_loopback_only(domain_id):
    def probe(env):
        out = subprocess.run([sys.executable, '-c', PROBE], env=env, capture_output=True,
                             text=True, timeout=60, check=True).stdout
        threads, addresses = out.strip().split('] [')
        return threads, addresses
    threads, addresses = probe(graph_env(domain_id))
    assert 'dds.udp' in threads and 'dds.shm' not in threads, threads
    assert addresses.strip('[]') == "'127.0.0.1'", addresses
    # the control: rmw's own LOCALHOST does run Fast DDS on shared memory
    rmw_localhost = dict(graph_env(domain_id), **{RANGE_VARIABLE: 'LOCALHOST'})
    for name in PROFILE_VARIABLES:
        rmw_localhost.pop(name, None)
    threads, _ = probe(rmw_localhost)
    assert 'dds.shm' in threads, threads
