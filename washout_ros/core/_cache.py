"""Point numba's cache at a folder keyed by the core's sources (see the package docstring)."""

import hashlib
import os
import pathlib
import tempfile

import numba


def _digest():
    h = hashlib.sha1()
    for path in sorted(pathlib.Path(__file__).parent.glob('*.py')):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _cache_dir():
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    if not os.access(os.path.dirname(base) or '.', os.W_OK) and not os.path.isdir(base):
        base = tempfile.gettempdir()
    return os.path.join(base, 'washout_ros', f'numba-{_digest()}')


if not os.environ.get('NUMBA_CACHE_DIR'):
    numba.config.CACHE_DIR = _cache_dir()
