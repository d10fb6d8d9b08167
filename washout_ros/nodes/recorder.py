"""``washout_recorder``: record chosen live topics into a rosbag2 bag (MCAP).

``washout_recorder --ros-args -p output:=runs/drive1 -p "topics:=[vehicle/imu,
platform/joint_states]"`` subscribes to each topic as soon as a publisher of it appears (its
type is taken from the graph, as ``ros2 bag record`` does) and writes every message with
:class:`washout_ros.bag.BagWriter`, so the bag has the layout of ``ros2 bag record --storage
mcap`` and opens in ``washout_replay``, ``rosbags`` and Foxglove. It is the way to record where
``ros2 bag record`` is not installed.

Decisions:

- Messages are written as they arrive (deserialised by rclpy and serialised again by
  :meth:`BagWriter.write`, about 60 us a message: BagWriter has no raw-bytes entry), with the
  log time of the node's clock at reception (sim time under ``use_sim_time``), as rosbag2
  does. The replay uses ``header.stamp``, not the log time.
- QoS, as ``ros2 bag record`` adapts it: reliable when every publisher found is reliable,
  best effort otherwise; volatile; keep last ``queue_depth`` (default 1000: one second at
  1 kHz). The offered QoS stored in the bag is that of the first publisher.
- The bag is built in a hidden folder and renamed into place when the node stops (Ctrl-C,
  SIGTERM, or ``max_messages`` reached): a recording is either complete or absent. A SIGKILL
  leaves the hidden ``.<name>.*.partial`` folder.
- **Nothing recorded is an error**: when the recorder stops without a single message, it
  writes no bag, says on stderr which topics never had a publisher, and exits with code 3
  (:data:`EXIT_NOTHING_RECORDED`). An empty recording is always a mistake (a topic name, the
  ``ROS_DOMAIN_ID``, a graph that was not running); failing here tells the user at once,
  where an empty bag would fail later in ``washout_replay`` or the optimizer, and would block
  the next recording to the same path.
- Ctrl-C, twice, or SIGTERM stop it cleanly (exit 0) and the closing log line still goes to
  ``rosout``: the context is shut down only after the bag is closed
  (:class:`washout_ros.nodes.common.ShutdownSignals`).

Parameters: ``output`` (bag folder, required), ``topics`` (list; default ``[vehicle/imu]``),
``overwrite`` (replace an existing bag), ``queue_depth``, ``max_messages`` (stop after that
many messages in all, 0: never), ``discovery_period_s``.
"""

import importlib
import sys

from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from washout_ros.bag import BagError, BagWriter
from washout_ros.core.errors import ConfigError
from washout_ros.nodes.common import declare, run, Spec

__all__ = ['RecorderNode', 'main', 'specs', 'EXIT_NOTHING_RECORDED']

#: Exit code when the recorder stopped without having recorded a single message.
EXIT_NOTHING_RECORDED = 3


def specs():
    return [
        Spec('output', '', 'bag folder to write (rosbag2 layout, MCAP storage)',
             read_only=True),
        Spec('topics', ['vehicle/imu'], 'topics to record (relative names resolve in the '
             "node's namespace)", read_only=True),
        Spec('overwrite', False, 'replace an existing bag at output', read_only=True),
        Spec('queue_depth', 1000, 'history depth of each subscription', 1, 100000,
             read_only=True),
        Spec('max_messages', 0, 'stop after this many messages in all (0: never)', 0,
             2**62, read_only=True),
        Spec('discovery_period_s', 0.2, 'how often to look for publishers of topics not yet '
             'subscribed, s', 0.01, 10.0, read_only=True),
    ]


def get_message(type_name):
    """The message class of ``pkg/msg/Name`` (rosidl_runtime_py is not installed here)."""
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


class RecorderNode(Node):
    """See the module docstring."""

    def __init__(self, **kwargs):
        super().__init__('washout_recorder', **kwargs)
        p = declare(self, specs())
        if not p['output']:
            raise ConfigError('output is empty: pass -p output:=<bag folder>')
        self._topics = [self.resolve_topic_name(t) for t in p['topics']]
        if not self._topics:
            raise ConfigError('topics is empty: pass -p "topics:=[vehicle/imu]"')
        self._depth = int(p['queue_depth'])
        self._max = int(p['max_messages'])
        try:
            self._bag = BagWriter(p['output'], overwrite=p['overwrite']).open()
        except BagError as exc:
            raise ConfigError(str(exc)) from None
        self._output = p['output']
        self._subs = {}
        self.counts = dict.fromkeys(self._topics, 0)
        self.done = False
        self._timer = self.create_timer(p['discovery_period_s'], self._discover)
        self.get_logger().info(f'recording {", ".join(self._topics)} into {self._output}')

    @property
    def message_count(self):
        return sum(self.counts.values())

    def _discover(self):
        known = dict(self.get_topic_names_and_types())
        for topic in self._topics:
            if topic in self._subs or topic not in known:
                continue
            type_name = known[topic][0]
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            try:
                msg_class = get_message(type_name)
            except (AttributeError, ModuleNotFoundError, ValueError):
                self.get_logger().error(f'{topic}: type {type_name} is unknown here; not '
                                        'recorded', once=True)
                continue
            reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                           for i in infos)
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self._depth,
                             reliability=ReliabilityPolicy.RELIABLE if reliable
                             else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.VOLATILE)
            self._bag.add_topic(topic, msg_class, infos[0].qos_profile)
            self._subs[topic] = self.create_subscription(
                msg_class, topic, lambda msg, t=topic: self._on_message(t, msg), qos)
            self.get_logger().info(f'subscribed to {topic} ({type_name}, '
                                   f'{"reliable" if reliable else "best effort"})')

    def _on_message(self, topic, msg):
        if self.done:
            return
        self._bag.write(topic, msg, self.get_clock().now().nanoseconds)
        self.counts[topic] += 1
        if self._max and self.message_count >= self._max:
            # the same path as Ctrl-C: the main loop ends and main's finish closes the bag
            self.done = True

    def close(self):
        """Finish the bag (idempotent); returns its path, or None when nothing was recorded
        (then no bag is written)."""
        if self._bag is None:
            return None if self.message_count == 0 else self._output
        if self.message_count == 0:
            self._bag.abort()
            self._bag = None
            silent = [t for t in self._topics if t not in self._subs]
            print(f'washout_recorder: nothing was recorded, so no bag was written at '
                  f'{self._output}; '
                  + (f'no publisher of {", ".join(silent)} appeared' if silent else
                     'the publishers sent nothing')
                  + ' (check the topic names and ROS_DOMAIN_ID, and that the graph runs)',
                  file=sys.stderr, flush=True)
            return None
        self._bag.close()
        self._bag = None
        self.get_logger().info(f'wrote {self._output}: ' + ', '.join(
            f'{t} {n}' for t, n in self.counts.items()))
        return self._output

    def destroy_node(self):
        self.close()
        return super().destroy_node()


def main(args=None):
    def finish(nodes):
        # the bag is closed before the middleware stops (common.run)
        return EXIT_NOTHING_RECORDED if nodes[0].close() is None else None

    try:
        return run(RecorderNode, args, specs(), default_params=False,
                   until=lambda nodes: nodes[0].done, finish=finish)
    except ParameterException as exc:
        print(f'washout_recorder: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    raise SystemExit(main())
