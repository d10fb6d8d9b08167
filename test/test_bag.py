"""Tests of washout_ros.bag against rclpy, the mcap reader, rosbags and rosbag2's formats."""

import math
import os
from pathlib import Path
import re

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Twist
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter
import numpy as np
import pytest
from rclpy.qos import qos_profile_sensor_data
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
from sensor_msgs.msg import Imu, JointState
import yaml

from washout_ros import bag
from washout_ros.bag import BagError, BagWriter

SEP = '=' * 80
# Keys that rosbag2 (jazzy, rosbag2_storage/include/rosbag2_storage/yaml.hpp and qos.cpp)
# encodes for metadata version 9.
BAG_KEYS = {
    'version', 'storage_identifier', 'duration', 'starting_time', 'message_count',
    'topics_with_message_count', 'compression_format', 'compression_mode',
    'relative_file_paths', 'files', 'custom_data', 'ros_distro'}
TOPIC_KEYS = {'name', 'type', 'serialization_format', 'offered_qos_profiles',
              'type_description_hash'}
QOS_KEYS = {'history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions'}
FILE_KEYS = {'path', 'starting_time', 'duration', 'message_count'}
# rmw_qos_*_policy_to_str spellings (rmw/src/qos_string_conversions.c), plus rosbag2's 'unknown'.
QOS_STRINGS = {
    'history': {'system_default', 'keep_last', 'keep_all', 'unknown'},
    'reliability': {'system_default', 'reliable', 'best_effort', 'best_available', 'unknown'},
    'durability': {'system_default', 'transient_local', 'volatile', 'best_available',
                   'unknown'},
    'liveliness': {'system_default', 'automatic', 'manual_by_topic', 'best_available',
                   'unknown'},
}


def stamp(ns):
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def make_imu(rng, t_ns, frame_id='base_link'):
    msg = Imu()
    msg.header.stamp = stamp(t_ns)
    msg.header.frame_id = frame_id
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = map(float, q)
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = map(
        float, rng.normal(size=3))
    msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = map(
        float, rng.normal(size=3) + [0.0, 0.0, 9.81])
    msg.orientation_covariance = rng.normal(size=9)
    msg.angular_velocity_covariance = rng.normal(size=9)
    msg.linear_acceleration_covariance = rng.normal(size=9)
    return msg


def make_twist(rng):
    msg = Twist()
    msg.linear.x, msg.linear.y, msg.linear.z = map(float, rng.normal(size=3))
    msg.angular.x, msg.angular.y, msg.angular.z = map(float, rng.normal(size=3))
    return msg


def make_joint_state(rng, t_ns, n):
    msg = JointState()
    msg.header.stamp = stamp(t_ns)
    msg.header.frame_id = 'platform'
    msg.name = [f'leg_{i + 1}' for i in range(n)]
    msg.position = rng.uniform(0.5, 1.0, size=n).tolist()
    msg.velocity = rng.normal(size=n).tolist()
    msg.effort = []
    return msg


def make_pose(rng, t_ns):
    msg = PoseStamped()
    msg.header.stamp = stamp(t_ns)
    msg.header.frame_id = 'platform_neutral'
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(
        float, rng.normal(size=3))
    msg.pose.orientation.z, msg.pose.orientation.w = 0.6, 0.8
    return msg


def assert_same(ours, theirs, where='msg'):
    """Field-by-field comparison of an rclpy message with a rosbags message (or two rclpy)."""
    if hasattr(ours, 'get_fields_and_field_types'):
        for name in ours.get_fields_and_field_types():
            assert_same(getattr(ours, name), getattr(theirs, name), f'{where}.{name}')
    elif isinstance(ours, (list, tuple)) and ours and hasattr(
            ours[0], 'get_fields_and_field_types'):
        assert len(ours) == len(theirs), where
        for i, (a, b) in enumerate(zip(ours, theirs)):
            assert_same(a, b, f'{where}[{i}]')
    elif isinstance(ours, (str, bool, int)):
        assert ours == theirs, where
        assert type(ours) is type(theirs), where
    elif isinstance(ours, float):
        assert isinstance(theirs, float), where
        assert ours == theirs or (math.isnan(ours) and math.isnan(theirs)), where
    else:
        a, b = np.asarray(ours), np.asarray(theirs)
        assert a.shape == b.shape, where
        np.testing.assert_array_equal(a, b, err_msg=where)


@pytest.fixture(scope='module')
def sample(tmp_path_factory):
    """A bag of the four types, written out of log-time order, and what was written."""
    rng = np.random.default_rng(7)
    path = tmp_path_factory.mktemp('bags') / 'sample'
    written = []
    t0 = 1_700_000_000_000_000_000
    for i in range(200):
        t = t0 + i * 1_000_000
        written.append(('/vehicle/imu', make_imu(rng, t, 'imu' + 'x' * (i % 11)), t))
        if i % 10 == 0:
            written.append(('/vehicle/cmd_vel', make_twist(rng), t + 1))
            written.append(('/platform/joint_states', make_joint_state(rng, t, 6), t + 2))
            written.append(('/platform/pose', make_pose(rng, t), t + 3))
    shuffled = [written[i] for i in rng.permutation(len(written))]
    with BagWriter(path) as writer:
        for k, (topic, msg, t) in enumerate(shuffled):
            # Relative and absolute names must land on the same topic.
            writer.write(topic.lstrip('/') if k % 2 else topic, msg, t)
    expected = sorted(written, key=lambda item: item[2])
    return path, expected


def test_round_trip_through_our_reader(sample):
    path, expected = sample
    got = list(bag.read_messages(path))
    assert [(t, n) for t, _, n in got] == [(t, n) for t, _, n in expected]
    for (_, ours, _), (_, original, _) in zip(got, expected):
        assert type(ours) is type(original)
        assert ours == original


def test_topic_filter_with_and_without_slash(sample):
    path, expected = sample
    want = [item for item in expected if item[0] == '/platform/joint_states']
    for name in ('platform/joint_states', '/platform/joint_states'):
        got = list(bag.read_messages(path, topics=[name]))
        assert len(got) == len(want) == 20
        assert all(a[1] == b[1] and a[2] == b[2] for a, b in zip(got, want))


def test_layout_and_metadata_as_rosbag2_writes_them(sample):
    path, expected = sample
    assert sorted(os.listdir(path)) == ['metadata.yaml', 'sample_0.mcap']
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert set(meta) == BAG_KEYS
    assert meta['version'] == 9
    assert meta['storage_identifier'] == 'mcap'
    assert meta['relative_file_paths'] == ['sample_0.mcap']
    times = [t for _, _, t in expected]
    assert meta['starting_time'] == {'nanoseconds_since_epoch': min(times)}
    assert meta['duration'] == {'nanoseconds': max(times) - min(times)}
    assert meta['message_count'] == len(expected)
    assert [set(f) for f in meta['files']] == [FILE_KEYS]
    assert meta['files'][0]['path'] == 'sample_0.mcap'
    assert meta['files'][0]['message_count'] == len(expected)
    counts = {}
    for topic, msg, _ in expected:
        counts[topic] = counts.get(topic, 0) + 1
    types = {'/vehicle/imu': 'sensor_msgs/msg/Imu', '/vehicle/cmd_vel': 'geometry_msgs/msg/Twist',
             '/platform/joint_states': 'sensor_msgs/msg/JointState',
             '/platform/pose': 'geometry_msgs/msg/PoseStamped'}
    listed = {}
    for entry in meta['topics_with_message_count']:
        topic = entry['topic_metadata']
        assert set(entry) == {'topic_metadata', 'message_count'}
        assert set(topic) == TOPIC_KEYS
        assert topic['serialization_format'] == 'cdr'
        assert re.fullmatch(r'RIHS01_[0-9a-f]{64}', topic['type_description_hash'])
        for qos in topic['offered_qos_profiles']:
            assert set(qos) == QOS_KEYS
            for key, allowed in QOS_STRINGS.items():
                assert qos[key] in allowed
        listed[topic['name']] = (topic['type'], entry['message_count'])
    assert listed == {name: (types[name], counts[name]) for name in counts}

    with open(path / 'sample_0.mcap', 'rb') as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == 'cdr'
            assert schema.encoding == 'ros2msg'
            assert schema.name == types[channel.topic]
            # rosbag2's MCAP plugin: the QoS as a YAML string, and the type hash.
            assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
            qos = yaml.safe_load(channel.metadata['offered_qos_profiles'])
            meta_topic = next(e['topic_metadata'] for e in meta['topics_with_message_count']
                              if e['topic_metadata']['name'] == channel.topic)
            assert qos == meta_topic['offered_qos_profiles']
            assert channel.metadata['topic_type_hash'] == meta_topic['type_description_hash']
        records = [m for m in reader.iter_metadata() if m.name == 'rosbag2']
        assert len(records) == 1
        assert yaml.safe_load(records[0].metadata['serialized_metadata']) == meta


def test_qos_profile_is_stored():
    profile = bag._qos_dict(qos_profile_sensor_data)
    assert profile['history'] == 'keep_last'
    assert profile['depth'] == 5
    assert profile['reliability'] == 'best_effort'
    assert profile['durability'] == 'volatile'


def test_rosbags_reads_our_bag_field_by_field(sample):
    path, expected = sample
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with RosbagsReader(path) as reader:
        assert reader.message_count == len(expected)
        got = [(c.topic, typestore.deserialize_cdr(raw, c.msgtype), t)
               for c, t, raw in reader.messages()]
    got.sort(key=lambda item: item[2])
    assert len(got) == len(expected)
    for (topic, theirs, t), (want_topic, ours, want_t) in zip(got, expected):
        assert (topic, t) == (want_topic, want_t)
        assert_same(ours, theirs)


def test_many_overlapping_chunks_come_out_in_log_time_order(tmp_path):
    rng = np.random.default_rng(4)
    path = tmp_path / 'chunks'
    times = (np.arange(600) * 1000 + rng.integers(-40_000, 40_000, 600)).tolist()
    with BagWriter(path, chunk_size=4096) as writer:
        for i, t in enumerate(times):
            writer.write('vehicle/imu', make_imu(rng, 10**9 + i, 'imu'), 10**6 + t)
            if i % 3 == 0:
                writer.write('vehicle/cmd_vel', make_twist(rng), 10**6 + t + 7)
    with open(path / 'chunks_0.mcap', 'rb') as stream:
        assert len(make_reader(stream).get_summary().chunk_indexes) > 20
    got = [t for _, _, t in bag.read_messages(path)]
    assert len(got) == 800
    assert got == sorted(got)
    imu = bag.read_imu(path)
    order = np.argsort(times, kind='stable')
    np.testing.assert_array_equal(imu.stamp_ns, 10**9 + order)


def test_payloads_are_exact_cdr(sample):
    # rosbags' own serialiser of the same message is the reference: same bytes, so no trailing
    # garbage after empty sequences and zeroed padding (deterministic bags).
    path, expected = sample
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with open(path / 'sample_0.mcap', 'rb') as stream:
        reader = make_reader(stream)
        got = sorted(((c.topic, r.log_time, s.name, r.data)
                      for s, c, r in reader.iter_messages()), key=lambda item: item[1])
    empty_effort = 0
    for (topic, t, msgtype, data), (_, msg, _) in zip(got, expected):
        theirs = typestore.deserialize_cdr(data, msgtype)
        assert data == bytes(typestore.serialize_cdr(theirs, msgtype)), (topic, t)
        assert deserialize_message(data, type(msg)) == msg
        empty_effort += msgtype == 'sensor_msgs/msg/JointState' and not len(msg.effort)
    assert empty_effort == 20


def test_rosbags_anyreader_accepts_our_schemas_and_hashes(sample):
    # AnyReader builds its types from our ros2msg schema texts and checks them against the
    # RIHS01 hashes we stored: both must be right for this to decode.
    path, expected = sample
    with AnyReader([path]) as reader:
        got = sorted(((c.topic, reader.deserialize(raw, c.msgtype), t)
                      for c, t, raw in reader.messages()), key=lambda item: item[2])
    for (_, theirs, _), (_, ours, _) in zip(got, expected):
        assert_same(ours, theirs)


def rosbags_imu(typestore, rng, t_ns, frame_id):
    types = typestore.types
    vector = types['geometry_msgs/msg/Vector3']
    return types['sensor_msgs/msg/Imu'](
        header=types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](
                sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000),
            frame_id=frame_id),
        orientation=types['geometry_msgs/msg/Quaternion'](*map(float, rng.normal(size=4))),
        orientation_covariance=rng.normal(size=9),
        angular_velocity=vector(*map(float, rng.normal(size=3))),
        angular_velocity_covariance=rng.normal(size=9),
        linear_acceleration=vector(*map(float, rng.normal(size=3))),
        linear_acceleration_covariance=rng.normal(size=9))


def write_rosbags_bag(path, messages, typestore, compressed=False, little_endian=True,
                      storage=StoragePlugin.MCAP):
    writer = RosbagsWriter(path, version=9, storage_plugin=storage)
    if compressed:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        connections = {}
        for topic, msgtype, msg, t in messages:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=typestore)
            data = typestore.serialize_cdr(msg, msgtype, little_endian=little_endian)
            writer.write(connections[topic], t, data)


@pytest.mark.parametrize('compressed, storage', [
    (False, StoragePlugin.MCAP), (True, StoragePlugin.MCAP), (False, StoragePlugin.SQLITE3)])
def test_rosbags_written_bag_read_by_ours(tmp_path, compressed, storage):
    # MCAP and rosbag2's sqlite3 storage (Humble's and Iron's default) alike
    typestore = get_typestore(Stores.ROS2_JAZZY)
    rng = np.random.default_rng(3)
    types = typestore.types
    messages = []
    for i in range(50):
        t = 5_000_000_000 + i * 10_000_000
        messages.append(('/vehicle/imu', 'sensor_msgs/msg/Imu',
                         rosbags_imu(typestore, rng, t, 'f' * (i % 9)), t))
        twist = types['geometry_msgs/msg/Twist'](
            linear=types['geometry_msgs/msg/Vector3'](float(i), 0.0, 0.0),
            angular=types['geometry_msgs/msg/Vector3'](0.0, 0.0, -float(i)))
        messages.append(('/vehicle/cmd_vel', 'geometry_msgs/msg/Twist', twist, t + 5))
    path = tmp_path / 'from_rosbags'
    write_rosbags_bag(path, messages, typestore, compressed=compressed, storage=storage)
    got = list(bag.read_messages(path))
    assert [(t, n) for t, _, n in got] == [(m[0], m[3]) for m in messages]
    for (_, ours, _), (_, _, theirs, _) in zip(got, messages):
        assert_same(ours, theirs)
    imu = bag.read_imu(path)
    imus = [m[2] for m in messages if m[0] == '/vehicle/imu']
    np.testing.assert_array_equal(
        imu.specific_force,
        [[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]
         for m in imus])
    np.testing.assert_array_equal(
        imu.stamp_ns, [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in imus])
    info = bag.bag_info(path)
    assert info.topic('vehicle/imu').message_count == 50
    assert info.topic('/vehicle/cmd_vel').type == 'geometry_msgs/msg/Twist'


def reference_imu_arrays(mcap_path, topic):
    """Independent decode: mcap's own reader and rclpy, message by message."""
    rows = []
    with open(mcap_path, 'rb') as stream:
        for _, _, record in make_reader(stream).iter_messages(topics=[topic]):
            msg = deserialize_message(record.data, Imu)
            rows.append((
                msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec,
                [msg.linear_acceleration.x, msg.linear_acceleration.y,
                 msg.linear_acceleration.z],
                [msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z],
                [msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w]))
    return (np.array([r[0] for r in rows], np.int64), np.array([r[1] for r in rows]),
            np.array([r[2] for r in rows]), np.array([r[3] for r in rows]))


@pytest.mark.parametrize('interleaved', [False, True])
def test_bulk_imu_equals_rclpy(tmp_path, interleaved):
    rng = np.random.default_rng(11)
    path = tmp_path / 'imu'
    with BagWriter(path) as writer:
        for i in range(3000):
            t = 10**9 + i * 1_000_000
            # Frame ids of 0..20 characters: every CDR alignment padding of the doubles.
            msg = make_imu(rng, t + int(rng.integers(0, 1000)), 'x' * (i % 21))
            writer.write('vehicle/imu', msg, t)
            if interleaved and i % 7 == 0:
                writer.write('platform/joint_states', make_joint_state(rng, t, i % 6 + 1), t)
    got = bag.read_imu(path, '/vehicle/imu')
    want = reference_imu_arrays(path / 'imu_0.mcap', '/vehicle/imu')
    assert got.stamp_ns.dtype == np.int64
    assert [a.shape for a in got] == [(3000,), (3000, 3), (3000, 3), (3000, 4)]
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize('layout', ['unchunked', 'no_message_index'])
def test_other_mcap_layouts(tmp_path, layout):
    # MCAP files that other writers make: no chunks at all, or chunks without message indexes.
    rng = np.random.default_rng(8)
    file = tmp_path / f'{layout}.mcap'
    options = ({'use_chunking': False} if layout == 'unchunked' else
               {'index_types': IndexType.CHUNK, 'chunk_size': 2048})
    written = []
    with open(file, 'wb') as stream:
        writer = McapWriter(stream, compression=CompressionType.NONE, **options)
        writer.start(profile='ros2', library='test')
        imu_schema = writer.register_schema(
            'sensor_msgs/msg/Imu', 'ros2msg',
            bag.message_definition('sensor_msgs/msg/Imu').encode())
        twist_schema = writer.register_schema(
            'geometry_msgs/msg/Twist', 'ros2msg',
            bag.message_definition('geometry_msgs/msg/Twist').encode())
        imu_channel = writer.register_channel('/vehicle/imu', 'cdr', imu_schema)
        twist_channel = writer.register_channel('/vehicle/cmd_vel', 'cdr', twist_schema)
        for i in range(120):
            msg = make_imu(rng, 10**9 + i, 'f' * (i % 5))
            writer.add_message(imu_channel, 100 + i, serialize_message(msg), 100 + i)
            written.append(msg)
            if i % 4 == 0:
                writer.add_message(twist_channel, 100 + i, serialize_message(make_twist(rng)),
                                   100 + i)
        writer.finish()
    got = bag.read_imu(file)
    for a, b in zip(got, reference_imu_arrays(file, '/vehicle/imu')):
        np.testing.assert_array_equal(a, b)
    assert len(got.stamp_ns) == 120
    messages = list(bag.read_messages(file, 'vehicle/imu'))
    assert [m for _, m, _ in messages] == written
    info = bag.bag_info(file)
    assert (info.topic('vehicle/cmd_vel').message_count, info.start_ns, info.end_ns) == (
        30, 100, 219)


def test_big_endian_imu_goes_through_rclpy(tmp_path):
    typestore = get_typestore(Stores.ROS2_JAZZY)
    rng = np.random.default_rng(5)
    messages = [('/vehicle/imu', 'sensor_msgs/msg/Imu',
                 rosbags_imu(typestore, rng, 10**9 + i, 'ab' * i), 10**9 + i) for i in range(8)]
    path = tmp_path / 'big_endian'
    write_rosbags_bag(path, messages, typestore, little_endian=False)
    got = bag.read_imu(path)
    np.testing.assert_array_equal(
        got.angular_velocity,
        [[m[2].angular_velocity.x, m[2].angular_velocity.y, m[2].angular_velocity.z]
         for m in messages])
    np.testing.assert_array_equal(got.stamp_ns, [m[3] for m in messages])


def test_imu_without_estimate_is_nan(tmp_path):
    rng = np.random.default_rng(2)
    path = tmp_path / 'nan'
    with BagWriter(path) as writer:
        for i in range(4):
            msg = make_imu(rng, i, 'imu')
            if i == 1:
                msg.orientation_covariance[0] = -1.0  # REP-145: no orientation estimate
            writer.write('vehicle/imu', msg, i)
    got = bag.read_imu(path)
    assert np.isnan(got.orientation[1]).all()
    assert np.isfinite(got.orientation[[0, 2, 3]]).all()
    assert np.isfinite(got.specific_force).all() and np.isfinite(got.angular_velocity).all()


def test_bag_info(sample):
    path, expected = sample
    info = bag.bag_info(path)
    times = [t for _, _, t in expected]
    assert (info.start_ns, info.end_ns) == (min(times), max(times))
    assert info.duration_ns == max(times) - min(times)
    assert info.message_count == len(expected)
    assert info.topic('vehicle/imu') == bag.TopicInfo(
        '/vehicle/imu', 'sensor_msgs/msg/Imu', 200, 'cdr')
    assert [t.name for t in info.topics] == sorted({t for t, _, _ in expected})
    assert bag.bag_info(path / 'sample_0.mcap').message_count == len(expected)


def test_bare_mcap_file_and_empty_bag(tmp_path, sample):
    path, expected = sample
    assert len(list(bag.read_messages(path / 'sample_0.mcap'))) == len(expected)
    empty = tmp_path / 'empty_bag'
    with BagWriter(empty) as writer:
        writer.add_topic('vehicle/imu', Imu)
    info = bag.bag_info(empty)
    assert (info.message_count, info.start_ns, info.duration_ns) == (0, None, 0)
    assert [a.shape for a in bag.read_imu(empty)] == [(0,), (0, 3), (0, 3), (0, 4)]
    meta = yaml.safe_load((empty / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['starting_time']['nanoseconds_since_epoch'] == 2**63 - 1  # as rosbag2 writes


def test_split_bag_without_metadata(tmp_path):
    # A folder of split files (<name>_<index>.mcap) read in index order, 2 before 10.
    folder = tmp_path / 'split'
    folder.mkdir()
    for index, t in ((10, 300), (2, 200), (0, 100)):
        with BagWriter(tmp_path / f'part{index}') as writer:
            writer.write('vehicle/cmd_vel', Twist(), t)
        os.replace(tmp_path / f'part{index}' / f'part{index}_0.mcap',
                   folder / f'split_{index}.mcap')
    assert [t for _, _, t in bag.read_messages(folder)] == [100, 200, 300]
    info = bag.bag_info(folder)
    assert (info.message_count, info.start_ns, info.end_ns) == (3, 100, 300)
    assert [f.name for f in info.files] == ['split_0.mcap', 'split_2.mcap', 'split_10.mcap']


def test_metadata_yaml_path_is_accepted(sample):
    path, expected = sample
    assert bag.bag_info(path / 'metadata.yaml').message_count == len(expected)


def test_schema_text_as_rosbag2_builds_it():
    text = bag.message_definition('rcl_interfaces/msg/ParameterEvent')
    # Order recorded by rosbag2 itself (ros2/rosbag2 rosbag2_cpp/test/.../only_topics.mcap).
    assert re.findall(r'^MSG: (.*)$', text, re.M) == [
        'builtin_interfaces/Time', 'rcl_interfaces/Parameter', 'rcl_interfaces/ParameterValue']
    sections = text.split(f'\n{SEP}\n')
    files = [bag._interface_file(name, '.msg') for name in (
        'rcl_interfaces/msg/ParameterEvent', 'builtin_interfaces/msg/Time',
        'rcl_interfaces/msg/Parameter', 'rcl_interfaces/msg/ParameterValue')]
    assert sections[0] == files[0].read_text()
    for section, file in zip(sections[1:], files[1:]):
        header, body = section.split('\n', 1)
        assert body == file.read_text()


def test_generated_definition_when_msg_files_are_missing(tmp_path, monkeypatch):
    real = bag._interface_file
    monkeypatch.setattr(
        bag, '_interface_file', lambda name, suffix: None if suffix == '.msg' else real(
            name, suffix))
    text = bag.message_definition('sensor_msgs/msg/Imu')
    assert '#' not in text
    typestore = get_typestore(Stores.ROS2_JAZZY)
    for section in text.split(f'{SEP}\n'):
        if section.startswith('MSG: '):
            header, body = section.split('\n', 1)
            name = header[5:].replace('/', '/msg/')
        else:
            name, body = 'sensor_msgs/msg/Imu', section
        parsed = get_types_from_msg(body, name)
        assert parsed[name][1] == typestore.fielddefs[name][1]
    # AnyReader parses the generated schemas and checks them against the installed RIHS01 hash.
    rng = np.random.default_rng(1)
    path = tmp_path / 'generated'
    with BagWriter(path) as writer:
        writer.write('vehicle/imu', make_imu(rng, 1, 'a'), 1)
        writer.write('platform/joint_states', make_joint_state(rng, 2, 6), 2)
    with AnyReader([path]) as reader:
        assert len([reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()]) == 2


def test_atomic_write(tmp_path):
    path = tmp_path / 'atomic'
    with pytest.raises(RuntimeError, match='boom'):
        with BagWriter(path) as writer:
            writer.write('vehicle/cmd_vel', Twist(), 1)
            raise RuntimeError('boom')
    assert not path.exists()
    assert os.listdir(tmp_path) == []
    with BagWriter(path) as writer:
        writer.write('vehicle/cmd_vel', Twist(), 1)
    with pytest.raises(BagError, match='exists; pass overwrite=True'):
        BagWriter(path)
    # An interrupted overwrite keeps the old bag.
    with pytest.raises(KeyboardInterrupt):
        with BagWriter(path, overwrite=True) as writer:
            writer.write('vehicle/cmd_vel', Twist(), 2)
            writer.write('vehicle/cmd_vel', Twist(), 3)
            raise KeyboardInterrupt
    assert [t for _, _, t in bag.read_messages(path)] == [1]
    with BagWriter(path, overwrite=True) as writer:
        writer.write('vehicle/cmd_vel', Twist(), 5)
    assert [t for _, _, t in bag.read_messages(path)] == [5]
    assert sorted(os.listdir(tmp_path)) == ['atomic']
    other = tmp_path / 'not_a_bag'
    other.mkdir()
    (other / 'notes.txt').write_text('keep me')
    with pytest.raises(BagError, match='not a rosbag2 bag folder'):
        BagWriter(other, overwrite=True)
    assert (other / 'notes.txt').read_text() == 'keep me'


def test_writer_errors(tmp_path):
    with BagWriter(tmp_path / 'w') as writer:
        writer.write('vehicle/imu', Imu(), 1)
        with pytest.raises(BagError, match='holds sensor_msgs/msg/Imu, not geometry_msgs'):
            writer.write('/vehicle/imu', Twist(), 2)
        with pytest.raises(BagError, match='integer number of nanoseconds'):
            writer.write('vehicle/imu', Imu(), 1.5)
        with pytest.raises(BagError, match=r'in \[0, 2\*\*63\)'):
            writer.write('vehicle/imu', Imu(), -1)
        with pytest.raises(BagError, match='not a ROS 2 message class'):
            writer.write('vehicle/other', object(), 3)
    with pytest.raises(BagError, match='without .mcap'):
        BagWriter(tmp_path / 'x.mcap')


def corrupt(path, offset, value=b'\xff' * 8):
    data = bytearray(path.read_bytes())
    data[offset:offset + len(value)] = value
    path.write_bytes(bytes(data))


@pytest.fixture
def small_bag(tmp_path):
    path = tmp_path / 'small'
    rng = np.random.default_rng(0)
    with BagWriter(path) as writer:
        for i in range(100):
            writer.write('vehicle/imu', make_imu(rng, i, 'imu'), i)
        writer.write('vehicle/cmd_vel', Twist(), 7)
    return path


def test_error_missing_path(tmp_path):
    with pytest.raises(BagError, match='no such file or folder'):
        bag.bag_info(tmp_path / 'nope')
    with pytest.raises(BagError, match='no such file or folder'):
        list(bag.read_messages(tmp_path / 'nope'))


def test_error_folder_without_mcap(tmp_path):
    (tmp_path / 'readme.txt').write_text('x')
    with pytest.raises(BagError, match='folder holds no .mcap or .db3 file'):
        bag.read_imu(tmp_path)


def test_error_empty_file(tmp_path):
    (tmp_path / 'e_0.mcap').write_bytes(b'')
    with pytest.raises(BagError, match=r'empty file \(0 bytes\)'):
        bag.read_imu(tmp_path)
    with pytest.raises(BagError, match=r'empty file \(0 bytes\)'):
        bag.bag_info(tmp_path / 'e_0.mcap')


def test_error_not_mcap(tmp_path):
    (tmp_path / 'x.mcap').write_bytes(b'hello world, not an mcap file at all')
    with pytest.raises(BagError, match='not an MCAP file'):
        bag.bag_info(tmp_path / 'x.mcap')


def test_error_truncated(small_bag):
    file = small_bag / 'small_0.mcap'
    data = file.read_bytes()
    file.write_bytes(data[:len(data) // 2])
    with pytest.raises(BagError, match='truncated MCAP file.*mcap recover'):
        bag.read_imu(small_bag)


def test_error_corrupted_chunk(small_bag):
    file = small_bag / 'small_0.mcap'
    corrupt(file, 3000)  # inside the first chunk's records
    with pytest.raises(BagError, match='corrupted MCAP file'):
        bag.read_imu(small_bag)
    with pytest.raises(BagError, match='corrupted MCAP file'):
        list(bag.read_messages(small_bag))


def test_error_corrupted_summary(small_bag):
    file = small_bag / 'small_0.mcap'
    size = file.stat().st_size
    corrupt(file, size - 8 - 20)  # the footer's summary offsets
    with pytest.raises(BagError, match='corrupted MCAP'):
        bag.bag_info(small_bag)


def test_error_missing_topic_lists_topics(small_bag):
    with pytest.raises(BagError, match=r"no topic 'platform/pose'; it has topics "
                                       r'/vehicle/cmd_vel \(geometry_msgs/msg/Twist\), '
                                       r'/vehicle/imu \(sensor_msgs/msg/Imu\)'):
        bag.read_imu(small_bag, 'platform/pose')
    with pytest.raises(BagError, match='no topic'):
        bag.read_messages(small_bag, topics=['nothing'])  # raised by the call, not next()


def test_error_wrong_type(small_bag):
    with pytest.raises(BagError, match='holds geometry_msgs/msg/Twist, not sensor_msgs/msg/Imu'):
        bag.read_imu(small_bag, 'vehicle/cmd_vel')


def test_error_unknown_message_type(tmp_path):
    typestore = get_typestore(Stores.ROS2_JAZZY)
    typestore.register(get_types_from_msg('float64 value\n', 'nowhere_msgs/msg/Thing'))
    thing = typestore.types['nowhere_msgs/msg/Thing'](value=1.0)
    path = tmp_path / 'unknown'
    write_rosbags_bag(path, [('/thing', 'nowhere_msgs/msg/Thing', thing, 1)], typestore)
    with pytest.raises(BagError, match="type 'nowhere_msgs/msg/Thing' of topic /thing is unknown"):
        bag.read_messages(path)
    with BagWriter(tmp_path / 'w') as writer:
        with pytest.raises(BagError, match='unknown to this Python'):
            writer.add_topic('thing', 'nowhere_msgs/msg/Thing')


def test_error_sqlite_and_bad_metadata(tmp_path):
    sqlite = tmp_path / 'sqlite'
    sqlite.mkdir()
    (sqlite / 'metadata.yaml').write_text(yaml.safe_dump(
        {'rosbag2_bagfile_information': {'storage_identifier': 'sqlite3',
                                         'relative_file_paths': ['sqlite_0.db3']}}))
    with pytest.raises(BagError, match='sqlite_0.db3: listed in metadata.yaml but missing'):
        bag.bag_info(sqlite)
    (sqlite / 'sqlite_0.db3').write_bytes(b'SQLite format 3\x00' + b'\x00' * 200)
    with pytest.raises(BagError, match='not a readable rosbag2 sqlite3 file'):
        bag.bag_info(sqlite)
    compressed = tmp_path / 'compressed'
    compressed.mkdir()
    (compressed / 'metadata.yaml').write_text(yaml.safe_dump(
        {'rosbag2_bagfile_information': {'storage_identifier': 'sqlite3',
                                         'compression_mode': 'MESSAGE',
                                         'relative_file_paths': ['c_0.db3']}}))
    with pytest.raises(BagError, match='sqlite3 bag with compressed messages'):
        bag.read_imu(compressed)
    other = tmp_path / 'other'
    other.mkdir()
    (other / 'metadata.yaml').write_text(yaml.safe_dump(
        {'rosbag2_bagfile_information': {'storage_identifier': 'ros1'}}))
    with pytest.raises(BagError, match="storage 'ros1' is not supported"):
        bag.bag_info(other)
    broken = tmp_path / 'broken'
    broken.mkdir()
    (broken / 'metadata.yaml').write_text('{{ not yaml')
    with pytest.raises(BagError, match='not a rosbag2 metadata file'):
        bag.bag_info(broken)


def test_errors_are_value_errors():
    assert issubclass(BagError, ValueError)
    assert Path(bag.__file__).name == 'bag.py'


@pytest.mark.parametrize('compression', [CompressionType.LZ4, CompressionType.ZSTD])
def test_compressed_chunks_and_an_unknown_compression(tmp_path, compression):
    # lz4 and zstd chunks decompress through mcap; a compression mcap does not know must not
    # be taken for uncompressed data (mcap's get_chunk_data_stream would)
    rng = np.random.default_rng(9)
    file = tmp_path / 'c.mcap'
    written = []
    with open(file, 'wb') as stream:
        writer = McapWriter(stream, compression=compression, chunk_size=4096)
        writer.start(profile='ros2', library='test')
        schema = writer.register_schema('sensor_msgs/msg/Imu', 'ros2msg',
                                        bag.message_definition('sensor_msgs/msg/Imu').encode())
        channel = writer.register_channel('/vehicle/imu', 'cdr', schema)
        for i in range(200):
            msg = make_imu(rng, 10**9 + i, 'imu')
            writer.add_message(channel, 100 + i, serialize_message(msg), 100 + i)
            written.append(msg)
        writer.finish()
    got = bag.read_imu(file)
    np.testing.assert_array_equal(got.angular_velocity, [
        [m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for m in written])
    name = compression.name.lower().encode()
    data = file.read_bytes()
    assert data.count(name) > 1
    file.write_bytes(data.replace(name, b'x' * len(name)))
    with pytest.raises(BagError, match=r"unknown chunk compression 'x+'; convert the bag"):
        bag.read_imu(file)
