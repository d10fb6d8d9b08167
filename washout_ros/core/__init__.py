"""The cueing core: all the mathematics, numpy/scipy/numba only (there is no ROS 2 code here).

Time arrives as arguments; nothing here reads a clock, logs through ROS or knows a message type.

Compiled kernels are cached by numba (``cache=True``). Numba keys a cache on the source file of
the function alone, but the kernels inline helpers from other modules (the fitness inlines the
washout's tilt step): after an edit or an upgrade of one module, another's cache would run the
old code. So the cache lives in a folder named by a digest of every core source file
(``_cache.py``), unless ``NUMBA_CACHE_DIR`` says otherwise.
"""

from washout_ros.core import _cache  # noqa: F401  (before any kernel is compiled)
from washout_ros.core.errors import (
    ConfigError,
    ConvergenceError,
    GeometryError,
    InputError,
    WashoutError,
)
from washout_ros.core.scenarios import make_scenario, Scenario
from washout_ros.core.transfer import transfer
from washout_ros.core.washout import WashoutFilter, WashoutOutput, WashoutParameters

__all__ = [
    'ConfigError', 'ConvergenceError', 'GeometryError', 'InputError', 'WashoutError',
    'make_scenario', 'Scenario', 'transfer', 'WashoutFilter', 'WashoutOutput',
    'WashoutParameters',
]
