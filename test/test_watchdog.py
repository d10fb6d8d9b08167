"""The last-resort exit (``nodes/watchdog.py``) ends a process whose interpreter is stuck in C
holding the GIL, as rclpy is in a Fast DDS teardown deadlock, and does nothing once disarmed.

Each case runs in a child process. The child blocks in a C call made with the GIL held
(``ctypes.PyDLL(None).sleep``), so neither a Python thread nor a signal handler could run:
only a timer thread the C library starts can end it. The waits are generous upper bounds on a
result that does not depend on the machine's speed.
"""

import subprocess
import sys

CHILD = """
import ctypes, sys
from washout_ros.nodes.watchdog import exit_later
disarm = exit_later({seconds}, {code}, {message!r})
{between}
print('blocking', flush=True)
ctypes.PyDLL(None).sleep({block})
print('returned', flush=True)
"""


def _child(seconds=0.5, code=7, message='teardown stuck 100% (test)', between='', block=30):
    source = CHILD.format(seconds=seconds, code=code, message=message, between=between,
                          block=block)
    return subprocess.run([sys.executable, '-c', source], capture_output=True, text=True,
                          timeout=120)


def test_it_ends_a_process_stuck_in_c_with_the_code_and_the_message():
    out = _child()
    assert out.returncode == 7, out
    assert 'blocking' in out.stdout and 'returned' not in out.stdout
    # warnx: "<program>: <message>", the % as given
    assert out.stderr.strip().endswith(': teardown stuck 100% (test)'), out.stderr


def test_exit_code_zero_is_an_exit_code_too():
    out = _child(code=0)
    assert out.returncode == 0 and 'returned' not in out.stdout, out


def test_disarmed_it_does_nothing():
    # disarmed at once; the child's own C call (2 s) returns and it exits normally. Were the
    # timers left armed, it would end with 7 after 0.5 s, before 'returned'.
    out = _child(between='disarm(); disarm()', block=2)
    assert out.returncode == 0, out
    assert 'returned' in out.stdout and 'teardown' not in out.stderr, out


def test_release_middleware_ends_a_teardown_that_hangs_with_the_nodes_exit_code():
    # the nodes' teardown path: a node whose destroy_node never returns (stuck in C with the
    # GIL, as rmw_destroy_node in the Fast DDS deadlock) still lets the process end, with the
    # code it would have returned, within TEARDOWN_TIMEOUT_S
    source = """
import ctypes, rclpy
from washout_ros.nodes.common import release_middleware
class Stuck:
    def destroy_node(self):
        ctypes.PyDLL(None).sleep(60)
rclpy.init()
release_middleware(None, [Stuck()], 5, 'stuck_node')
print('returned', flush=True)
"""
    out = subprocess.run([sys.executable, '-c', source], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 5, out
    assert 'returned' not in out.stdout
    assert 'stuck_node: the middleware did not finish stopping within' in out.stderr, out
