"""Messages <-> arrays: the only module where ROS messages and the core's numbers meet.

The 1 kHz topics travel as serialized CDR bytes, read and written here with ``struct`` (see
*Serialized fast path* below: about 1-3 us a message where rclpy's own conversion costs
12-35 us); the low-rate ones (diagnostics, markers) and the fallbacks are message objects.

Conventions (REP-103, REP-145, ``../shared/DESIGN.md``)
-------------------------------------------------------
- Stamps are integer nanoseconds (``sec * 1e9 + nanosec``), the resolution of
  ``builtin_interfaces/Time`` and the core's time base.
- ``sensor_msgs/Imu``: ``linear_acceleration`` is specific force (``+g`` on z at rest),
  ``angular_velocity`` in rad/s, both in the message's frame. No orientation is estimated, so
  the orientation is the identity with ``orientation_covariance[0] = -1`` (sensor_msgs:
  "orientation not provided"); the other covariances are 0 ("unknown").
- A platform pose ``[x, y, z, roll, pitch, yaw]`` (m, rad, ``R = Rz(yaw) Ry(pitch) Rx(roll)``)
  relative to neutral is a ``PoseStamped`` whose frame is the neutral platform frame; the
  quaternion is that of ``R``.
- A pose rate ``[xdot, ydot, zdot, rolldot, pitchdot, yawdot]`` (Euler-angle rates) is a
  ``TwistStamped`` in the same frame: ``linear`` = translation rate, ``angular`` = the angular
  velocity ``omega = E(q) [rolldot, pitchdot, yawdot]`` expressed in the neutral frame (a
  twist's angular part is an angular velocity, not Euler rates), with
  ``E = [Rz Ry e_x, Rz e_y, e_z]``.
- ``sensor_msgs/JointState``: actuators ``leg_1`` ... ``leg_6``, ``position`` = length (m),
  ``velocity`` = length rate (m/s), ``effort`` empty.
"""

import math
import struct

from builtin_interfaces.msg import Duration as DurationMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PoseStamped
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

__all__ = [
    'stamp_to_ns', 'set_stamp', 'finite', 'imu_to_arrays', 'euler_to_quaternion',
    'quaternion_to_euler', 'pose_to_array', 'twist_to_rates', 'joint_state_to_arrays',
    'diagnostic_array', 'diagnostic_values', 'platform_markers', 'DIAGNOSTIC_LEVELS',
    'ImuWriter', 'PoseWriter', 'TwistWriter', 'JointStateWriter', 'imu_from_bytes',
    'pose_from_bytes', 'joint_state_from_bytes', 'Float64ArrayWriter', 'ordered_by_names',
]

_NS = 1_000_000_000

#: ``diagnostic_msgs/DiagnosticStatus`` levels by name.
DIAGNOSTIC_LEVELS = {'ok': DiagnosticStatus.OK, 'warn': DiagnosticStatus.WARN,
                     'error': DiagnosticStatus.ERROR, 'stale': DiagnosticStatus.STALE}


# ------------------------------------------------------------------------------------------
# Time and checks
# ------------------------------------------------------------------------------------------

def stamp_to_ns(stamp):
    """``builtin_interfaces/Time`` -> int nanoseconds."""
    return stamp.sec * _NS + stamp.nanosec


def set_stamp(stamp, stamp_ns):
    """Write int nanoseconds into a ``builtin_interfaces/Time`` (in place)."""
    sec, nanosec = divmod(int(stamp_ns), _NS)
    stamp.sec = sec
    stamp.nanosec = nanosec


def finite(*values):
    """True when every value is finite.

    One sum: NaN and +-Inf both propagate into it (Inf - Inf is NaN). Finite values beyond
    1e307 can overflow it and are rejected too, which no physical motion signal reaches.
    """
    return math.isfinite(sum(values))


# ------------------------------------------------------------------------------------------
# Imu
# ------------------------------------------------------------------------------------------

def imu_to_arrays(msg):
    """``Imu`` -> ``(stamp_ns, (fx, fy, fz), (wx, wy, wz))``; values as floats (m/s^2, rad/s).

    Finiteness is the caller's check (:func:`finite`), so a bad sample can be counted.
    """
    a = msg.linear_acceleration
    g = msg.angular_velocity
    return stamp_to_ns(msg.header.stamp), (a.x, a.y, a.z), (g.x, g.y, g.z)


# ------------------------------------------------------------------------------------------
# Pose and twist
# ------------------------------------------------------------------------------------------

def euler_to_quaternion(roll, pitch, yaw):
    """Quaternion ``(x, y, z, w)`` of ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def quaternion_to_euler(x, y, z, w):
    """``(roll, pitch, yaw)`` (rad) of a quaternion, normalised first; None if it has no norm.

    The inverse of :func:`euler_to_quaternion` for ``|pitch| < pi/2`` (a platform never comes
    near the gimbal lock at 90 deg).
    """
    n2 = x * x + y * y + z * z + w * w
    if not (n2 > 1e-12 and math.isfinite(n2)):
        return None
    s = 1.0 / math.sqrt(n2)
    x, y, z, w = x * s, y * s, z * s, w * s
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sp = 2.0 * (w * y - z * x)
    pitch = math.asin(1.0 if sp > 1.0 else -1.0 if sp < -1.0 else sp)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def pose_to_array(msg):
    """``PoseStamped`` -> ``(stamp_ns, [x, y, z, roll, pitch, yaw])``; pose None when the
    message has a non-finite position or an unusable quaternion."""
    p = msg.pose.position
    o = msg.pose.orientation
    if not finite(p.x, p.y, p.z):
        return stamp_to_ns(msg.header.stamp), None
    rpy = quaternion_to_euler(o.x, o.y, o.z, o.w)
    if rpy is None:
        return stamp_to_ns(msg.header.stamp), None
    return stamp_to_ns(msg.header.stamp), [p.x, p.y, p.z, rpy[0], rpy[1], rpy[2]]


def twist_to_rates(msg, pose):
    """Inverse of :func:`fill_twist`: ``(stamp_ns, pose rate (6,))`` at ``pose`` (6,)."""
    v = msg.twist.linear
    w = msg.twist.angular
    cp, sp = math.cos(pose[4]), math.sin(pose[4])
    cy, sy = math.cos(pose[5]), math.sin(pose[5])
    # E = [[cy cp, -sy, 0], [sy cp, cy, 0], [-sp, 0, 1]]: solve the upper 2x2, then yaw.
    dr = (cy * w.x + sy * w.y) / cp
    dp = -sy * w.x + cy * w.y
    dy = w.z + sp * dr
    return stamp_to_ns(msg.header.stamp), [v.x, v.y, v.z, dr, dp, dy]


# ------------------------------------------------------------------------------------------
# Joint states
# ------------------------------------------------------------------------------------------

def joint_state_to_arrays(msg, names):
    """``JointState`` -> ``(stamp_ns, lengths, rates)`` in the order of ``names``.

    ``lengths`` is None when a name is missing, the arrays are short or a value is not finite;
    ``rates`` is None when the message has no usable velocities.
    """
    return _ordered(stamp_to_ns(msg.header.stamp), msg.name, msg.position, msg.velocity, names)


def _ordered(stamp_ns, got, position, velocity, names):
    if got is names or list(got) == list(names):
        order = None
    else:
        index = {n: i for i, n in enumerate(got)}
        if any(n not in index for n in names):
            return stamp_ns, None, None
        order = [index[n] for n in names]
    n = len(got)
    if len(position) != n:
        return stamp_ns, None, None
    lengths = list(position) if order is None else [position[i] for i in order]
    if not finite(*lengths):
        return stamp_ns, None, None
    rates = None
    if len(velocity) == n:
        rates = list(velocity) if order is None else [velocity[i] for i in order]
        if not finite(*rates):
            rates = None
    return stamp_ns, lengths, rates


# ------------------------------------------------------------------------------------------
# Diagnostics
# ------------------------------------------------------------------------------------------

def _format(value):
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)


def diagnostic_array(stamp_ns, statuses):
    """A ``DiagnosticArray`` from ``(name, level, message, hardware_id, values)`` tuples.

    ``level`` is a key of :data:`DIAGNOSTIC_LEVELS`; ``values`` a dict whose values are
    formatted (floats with 6 significant digits).
    """
    msg = DiagnosticArray()
    set_stamp(msg.header.stamp, stamp_ns)
    for name, level, message, hardware_id, values in statuses:
        st = DiagnosticStatus()
        st.level = DIAGNOSTIC_LEVELS[level]
        st.name = name
        st.message = message
        st.hardware_id = hardware_id
        st.values = [KeyValue(key=str(k), value=_format(v)) for k, v in values.items()]
        msg.status.append(st)
    return msg


def diagnostic_values(msg):
    """``[(status name, {key: value})]`` of a ``DiagnosticArray`` (values as text)."""
    return [(st.name, {kv.key: kv.value for kv in st.values}) for st in msg.status]


# ------------------------------------------------------------------------------------------
# Markers
# ------------------------------------------------------------------------------------------

def _color(r, g, b, a=1.0):
    return ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a))


def _points(rows):
    return [Point(x=float(r[0]), y=float(r[1]), z=float(r[2])) for r in rows]


def platform_markers(stamp_ns, frame_id, base_joints, platform_joints, leg_colors, ns='platform',
                     line_width_m=0.02):
    """``MarkerArray`` of the base, the moving platform and the six actuators.

    Parameters
    ----------
    stamp_ns : int
    frame_id : str
        The platform base frame (origin at the centre of the base joints, z up).
    base_joints, platform_joints : array_like, shape (6, 3)
        Joint positions in that frame, m (platform joints of the current pose).
    leg_colors : array_like, shape (6, 3)
        RGB in [0, 1] of each actuator (see :mod:`washout_ros.nodes.markers`).
    """
    stamp_sec, stamp_nsec = divmod(int(stamp_ns), _NS)
    out = MarkerArray()

    def marker(mid, kind, color):
        m = Marker()
        m.header.frame_id = frame_id
        m.header.stamp.sec = stamp_sec
        m.header.stamp.nanosec = stamp_nsec
        m.ns = ns
        m.id = mid
        m.type = kind
        m.action = Marker.ADD
        m.pose.orientation.w = 1.0
        m.scale.x = float(line_width_m)
        m.color = color
        m.lifetime = DurationMsg(sec=0, nanosec=0)
        return m

    base = marker(0, Marker.LINE_STRIP, _color(0.5, 0.5, 0.5))
    base.points = _points(list(base_joints) + [base_joints[0]])
    top = marker(1, Marker.LINE_STRIP, _color(0.2, 0.4, 0.9))
    top.points = _points(list(platform_joints) + [platform_joints[0]])
    legs = marker(2, Marker.LINE_LIST, _color(1.0, 1.0, 1.0))
    legs.scale.x = 1.5 * float(line_width_m)
    pts = []
    cols = []
    for i in range(6):
        pts += [base_joints[i], platform_joints[i]]
        c = _color(*leg_colors[i])
        cols += [c, c]
    legs.points = _points(pts)
    legs.colors = cols
    out.markers = [base, top, legs]
    return out


# ------------------------------------------------------------------------------------------
# Serialized (CDR) fast path
# ------------------------------------------------------------------------------------------
#
# rclpy turns a received message into Python objects field by field (about 35 us for an Imu)
# and builds the CDR bytes of a published one the same way (about 12 us). At 1 kHz, with two
# to four messages per sample and process, that is more than the cueing itself. The hot
# topics therefore travel as serialized bytes (``create_subscription(..., raw=True)``,
# ``publish(bytes)``), read and written here with ``struct`` at fixed offsets.
#
# Format: the ROS 2 serialization of these types is plain CDR (XCDR1): a 4-byte encapsulation
# header (0x00 0x01 = little endian, 0x00 0x00 = big endian, then two option bytes), then the
# fields in declaration order, each aligned to its own size (strings and sequence lengths to
# 4, doubles to 8) counted from the end of the encapsulation header; a string is a uint32
# length including the terminating NUL, then the bytes and the NUL. A payload with any other
# encapsulation is handed to ``rclpy.serialization.deserialize_message`` instead, so nothing is
# ever misread. test_nodes.py checks every reader and writer against rclpy's own serializer.

_ENCAPSULATION = {b'\x00\x01': '<', b'\x00\x00': '>'}
_LE = struct.Struct('<iI')


class _CdrBuilder:
    """Little-endian CDR bytes, aligned from the end of the encapsulation header."""

    def __init__(self):
        self.buf = bytearray(b'\x00\x01\x00\x00')

    def align(self, n):
        rel = len(self.buf) - 4
        self.buf += b'\x00' * (-rel % n)

    def u32(self, value):
        self.align(4)
        self.buf += struct.pack('<I', value)

    def stamp(self):
        self.align(4)
        at = len(self.buf)
        self.buf += b'\x00' * 8
        return at

    def string(self, text):
        data = text.encode('utf-8') + b'\x00'
        self.u32(len(data))
        self.buf += data

    def doubles(self, values):
        self.align(8)
        at = len(self.buf)
        self.buf += struct.pack(f'<{len(values)}d', *values)
        return at

    def finish(self):
        # rmw_fastrtps pads the payload to a multiple of 8; keep the same length
        self.align(8)
        return self.buf


def _stamped(template, offset, stamp_ns):
    """A copy of ``template`` with the stamp (int ns) written at ``offset``."""
    buf = bytearray(template)
    sec, nanosec = divmod(int(stamp_ns), _NS)
    _LE.pack_into(buf, offset, sec, nanosec)
    return buf


class ImuWriter:
    """Serialized ``sensor_msgs/Imu`` with a fixed frame, orientation not provided."""

    def __init__(self, frame_id):
        b = _CdrBuilder()
        self._stamp = b.stamp()
        b.string(frame_id)
        b.doubles([0.0, 0.0, 0.0, 1.0, -1.0] + [0.0] * 8)   # orientation, its covariance
        self._w = b.doubles([0.0] * 12)
        self._f = b.doubles([0.0] * 12)
        self._template = bytes(b.finish())

    def pack(self, stamp_ns, specific_force, angular_velocity):
        """Bytes of an Imu: stamp (int ns), specific force (3, m/s^2), angular velocity (3)."""
        buf = _stamped(self._template, self._stamp, stamp_ns)
        _3D.pack_into(buf, self._w, angular_velocity[0], angular_velocity[1],
                      angular_velocity[2])
        _3D.pack_into(buf, self._f, specific_force[0], specific_force[1], specific_force[2])
        return bytes(buf)


class PoseWriter:
    """Serialized ``geometry_msgs/PoseStamped`` of a pose ``[x, y, z, roll, pitch, yaw]``."""

    def __init__(self, frame_id):
        b = _CdrBuilder()
        self._stamp = b.stamp()
        b.string(frame_id)
        self._pose = b.doubles([0.0] * 7)
        self._template = bytes(b.finish())

    def pack(self, stamp_ns, pose):
        buf = _stamped(self._template, self._stamp, stamp_ns)
        q = euler_to_quaternion(float(pose[3]), float(pose[4]), float(pose[5]))
        _7D.pack_into(buf, self._pose, pose[0], pose[1], pose[2], *q)
        return bytes(buf)


class TwistWriter:
    """Serialized ``geometry_msgs/TwistStamped`` of a pose rate at a pose (module docstring:
    ``angular = E(pose) @ euler_rates``)."""

    def __init__(self, frame_id):
        b = _CdrBuilder()
        self._stamp = b.stamp()
        b.string(frame_id)
        self._twist = b.doubles([0.0] * 6)
        self._template = bytes(b.finish())

    def pack(self, stamp_ns, pose, pose_rate):
        buf = _stamped(self._template, self._stamp, stamp_ns)
        dr, dp, dy = float(pose_rate[3]), float(pose_rate[4]), float(pose_rate[5])
        cp, sp = math.cos(pose[4]), math.sin(pose[4])
        cy, sy = math.cos(pose[5]), math.sin(pose[5])
        _6D.pack_into(buf, self._twist, pose_rate[0], pose_rate[1], pose_rate[2],
                      cy * cp * dr - sy * dp, sy * cp * dr + cy * dp, -sp * dr + dy)
        return bytes(buf)


class JointStateWriter:
    """Serialized ``sensor_msgs/JointState``: fixed names, positions and velocities, no
    effort."""

    def __init__(self, names, frame_id=''):
        self.names = tuple(names)
        n = len(self.names)
        b = _CdrBuilder()
        self._stamp = b.stamp()
        b.string(frame_id)
        b.u32(n)
        for name in self.names:
            b.string(name)
        b.u32(n)
        self._position = b.doubles([0.0] * n)
        b.u32(n)
        self._velocity = b.doubles([0.0] * n)
        b.u32(0)
        self._template = bytes(b.finish())
        self._nd = struct.Struct(f'<{n}d')

    def pack(self, stamp_ns, positions, velocities):
        buf = _stamped(self._template, self._stamp, stamp_ns)
        self._nd.pack_into(buf, self._position, *positions)
        self._nd.pack_into(buf, self._velocity, *velocities)
        return bytes(buf)


class Float64ArrayWriter:
    """Serialized ``std_msgs/Float64MultiArray`` of ``n`` values with an empty layout.

    The message ``forward_command_controller`` (ros2_control's position, velocity and effort
    controllers) takes on its ``~/commands`` topic: ``data[i]`` is the command of the
    controller's ``joints[i]``, ``layout`` is ignored (``dim`` empty, ``data_offset`` 0).
    """

    def __init__(self, n):
        b = _CdrBuilder()
        b.u32(0)                     # layout.dim: empty sequence
        b.u32(0)                     # layout.data_offset
        b.u32(n)
        self._data = b.doubles([0.0] * n) if n else len(b.buf)
        self._template = bytes(b.finish())
        self._nd = struct.Struct(f'<{n}d')

    def pack(self, values):
        buf = bytearray(self._template)
        self._nd.pack_into(buf, self._data, *values)
        return bytes(buf)


def ordered_by_names(values, names, order):
    """``values`` (one per name of ``names``) rearranged in the order of ``order`` (a
    permutation of ``names``, e.g. a controller's joint list)."""
    index = {n: i for i, n in enumerate(names)}
    return [values[index[n]] for n in order]


_3D = struct.Struct('<3d')
_6D = struct.Struct('<6d')
_7D = struct.Struct('<7d')


def _after_header(data, order):
    """``(stamp_ns, offset)`` of a serialized message that starts with a std_msgs/Header."""
    sec, nanosec, length = struct.unpack_from(order + 'iII', data, 4)
    return sec * _NS + nanosec, 16 + length


def _align(offset, n):
    rel = offset - 4
    return offset + (-rel % n)


def _order(data):
    return _ENCAPSULATION.get(bytes(data[0:2]))


def imu_from_bytes(data):
    """Serialized ``Imu`` -> ``(stamp_ns, (fx, fy, fz), (wx, wy, wz))`` like
    :func:`imu_to_arrays`."""
    order = _order(data)
    if order is None:
        return imu_to_arrays(deserialize_message(data, Imu))
    stamp_ns, off = _after_header(data, order)
    off = _align(off, 8)
    w = struct.unpack_from(order + '3d', data, off + 13 * 8)
    f = struct.unpack_from(order + '3d', data, off + 25 * 8)
    return stamp_ns, f, w


def pose_from_bytes(data):
    """Serialized ``PoseStamped`` -> ``(stamp_ns, pose or None)`` like :func:`pose_to_array`."""
    order = _order(data)
    if order is None:
        return pose_to_array(deserialize_message(data, PoseStamped))
    stamp_ns, off = _after_header(data, order)
    x, y, z, qx, qy, qz, qw = struct.unpack_from(order + '7d', data, _align(off, 8))
    if not finite(x, y, z):
        return stamp_ns, None
    rpy = quaternion_to_euler(qx, qy, qz, qw)
    if rpy is None:
        return stamp_ns, None
    return stamp_ns, [x, y, z, rpy[0], rpy[1], rpy[2]]


def _double_sequence(data, order, off):
    off = _align(off, 4)
    (n,) = struct.unpack_from(order + 'I', data, off)
    off += 4
    if n:
        off = _align(off, 8)
    return struct.unpack_from(f'{order}{n}d', data, off), off + 8 * n


def joint_state_from_bytes(data, names):
    """Serialized ``JointState`` -> ``(stamp_ns, lengths, rates)`` like
    :func:`joint_state_to_arrays`."""
    order = _order(data)
    if order is None:
        return joint_state_to_arrays(deserialize_message(data, JointState), names)
    stamp_ns, off = _after_header(data, order)
    try:
        off = _align(off, 4)
        (count,) = struct.unpack_from(order + 'I', data, off)
        off += 4
        got = []
        u32 = order + 'I'
        for _ in range(count):
            off += -(off - 4) % 4
            (length,) = struct.unpack_from(u32, data, off)
            got.append(data[off + 4:off + 3 + length])
            off += 4 + length
        position, off = _double_sequence(data, order, off)
        velocity, off = _double_sequence(data, order, off)
    except struct.error:
        return stamp_ns, None, None
    if got == [n.encode('utf-8') for n in names]:
        got = names
    else:
        got = [bytes(g).decode('utf-8', 'replace') for g in got]
    return _ordered(stamp_ns, got, position, velocity, names)
