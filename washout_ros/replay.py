"""``washout_replay``: bag replay evaluation, offline, through the same core as the live graph.

``washout_replay BAG [--params-file F ...] [--washout-position X Y Z] [--method M [--preview]]
--out DIR [--plots] [--topic vehicle/imu]`` reads the ``sensor_msgs/Imu`` topic of a rosbag2
bag in bulk (:func:`washout_ros.bag.read_imu`) and runs
:func:`washout_ros.core.chain.simulate` over it: the transfer to the washout position, the
cueing method, the actuator limits, each occupant's perception in the vehicle and in the
simulator, and the fidelity figures. The live nodes run the same core objects one sample at a
time, so the actuator lengths here equal the ``platform/joint_states`` of the live graph fed
the same messages (``test/test_replay.py``).

The cueing method is the parameter files' ``method`` or ``--method``: ``classical`` (the
washout filter); ``mpc``, the model predictive cueing of :mod:`washout_ros.core.mpc`, which
with ``--preview`` sees the bag's own future instead of holding the present motion over its
horizon; ``optimal``, the bound: one optimisation over the whole bag with the MPC's cost,
thresholds and limits (:class:`~washout_ros.core.mpc.OptimalCueing`).

Every interval comes from ``header.stamp``, as in the live nodes; the log times are not used.

Stamp gaps: where two samples are more than ``max_gap_s`` apart (the ``washout_filter``
parameter of the parameter files, default 0.25 s), the live ``washout_filter`` resets its
filters and ``inverse_kinematics`` fades the platform to neutral and back. The replay runs
straight through (the filters integrate across the gap exactly), so after a gap its results
differ from the live graph's. It reports the gaps in ``metrics.json`` (``stamp_gaps``) and
warns on stderr.

Outputs (each written to a temporary file in ``DIR`` and moved into place with ``os.replace``,
so a reader never sees half a file and an interrupt leaves the previous file):

``timeseries.csv``
    One row per sample; columns (:func:`timeseries_columns`):

    - ``stamp_ns``: ``header.stamp``, ns; ``time_s``: seconds from the first sample;
    - ``x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad``: platform pose relative to neutral after
      the actuator limits (what the platform does), REP-103, ``R = Rz(yaw) Ry(pitch) Rx(roll)``;
    - ``leg_1_m`` ... ``leg_6_m``: actuator lengths, joint to joint, m;
    - per occupant ``<name>``, for ``<where>`` in ``vehicle``, ``simulator``: the perceived
      specific force ``<name>_<where>_fx_m_s2, _fy_m_s2, _fz_m_s2`` (m/s^2, head frame) and
      angular velocity ``<name>_<where>_wx_rad_s, _wy_rad_s, _wz_rad_s`` (rad/s), after the
      vestibular model (the ``sensation/<name>/<where>`` topics of the live graph).

``metrics.json``
    ``washout_position_m``; ``fidelity`` per occupant (MSE per column and per quantity,
    eq. 6, and correlation; :class:`~washout_ros.core.fidelity.Fidelity`); ``actuator_usage``
    (mean and peak of ``sum_i |l_i - l_i,neutral|``, m, the paper's Fig. 8 measure);
    ``limit_cuts`` (samples and fraction where the limits scaled translation, rotation or the
    rate); ``stamp_gaps`` (the threshold, how many, the largest and when the first ten start,
    s from the first sample); the bag, topic, samples and duration.

``fig5_perception.png``, ``fig7_pose.png``, ``fig8_actuators.png`` (``--plots``)
    In the spirit of the paper's Figs. 5, 7 and 8: perceived specific force and angular
    velocity, vehicle against simulator, per occupant, on the axis that moves most in the
    vehicle (surge and pitch for the paper's signals); the platform pose; the six actuator lengths
    with their limits and the actuator usage. Drawn with matplotlib's Agg backend.

Errors (a missing bag, a bag without the topic, a truncated or corrupt ``.mcap``, a topic of
another type, a malformed parameter file, signals the core refuses) end the program with exit
code 1 and one line on stderr, without a traceback; bad options give argparse's exit code 2.
"""

import argparse
import json
import os
from pathlib import Path
import sys
import tempfile

import numba
import numpy as np

from washout_ros.bag import BagError, read_imu
from washout_ros.core import config as cfg
from washout_ros.core.chain import config_from_parameters, simulate
from washout_ros.core.config import OFFLINE_METHODS
from washout_ros.core.errors import WashoutError
from washout_ros.core.fidelity import warnings_for
from washout_ros.core.platform import LEG_NAMES
from washout_ros.core.safety import DEFAULT_MAX_GAP_S

__all__ = ['ReplayResult', 'load_merged_config', 'load_merged_parameters', 'replay',
           'timeseries_columns', 'timeseries_array', 'metrics', 'write_outputs', 'write_plots',
           'atomic_write', 'main', 'DEFAULT_TOPIC']

DEFAULT_TOPIC = 'vehicle/imu'
_POSE_COLUMNS = ('x_m', 'y_m', 'z_m', 'roll_rad', 'pitch_rad', 'yaw_rad')
_SIGNAL_COLUMNS = ('fx_m_s2', 'fy_m_s2', 'fz_m_s2', 'wx_rad_s', 'wy_rad_s', 'wz_rad_s')
_WHERE = ('vehicle', 'simulator')


class ReplayResult:
    """What a replay produced.

    Attributes
    ----------
    stamp_ns : numpy.ndarray, shape (N,), int64
        ``header.stamp`` of each sample, ns.
    simulation : washout_ros.core.chain.SimulationResult
    config : washout_ros.core.chain.SimulatorConfig
    bag : str
    topic : str
    method : str, the cueing method that ran
    preview : bool, the MPC saw the bag's future
    """

    def __init__(self, stamp_ns, simulation, config, bag, topic, max_gap_s=DEFAULT_MAX_GAP_S,
                 method='classical', preview=False):
        self.method = method
        self.preview = preview
        self.stamp_ns = stamp_ns
        self.simulation = simulation
        self.config = config
        self.bag = str(bag)
        self.topic = topic
        self.max_gap_s = float(max_gap_s)

    def stamp_gaps(self):
        """Intervals longer than ``max_gap_s``: dict of threshold, count, largest, starts."""
        dt = np.diff(np.asarray(self.stamp_ns, dtype=np.int64))
        big = np.flatnonzero(dt > int(round(self.max_gap_s * 1e9)))
        t0 = int(self.stamp_ns[0])
        return {'threshold_s': self.max_gap_s, 'count': int(big.size),
                'largest_s': float(dt.max() * 1e-9) if dt.size else 0.0,
                'first_starts_s': [float((int(self.stamp_ns[i]) - t0) * 1e-9) for i in big[:10]]}


def load_merged_parameters(params_files=()):
    """Flattened parameters of one or more parameter files, later files overriding.

    As the live nodes do: the bundled ``config/washout.yaml`` first, then each given file's
    ``/**`` section (and a ``washout_filter`` section, the node whose parameters the offline
    chain mirrors), in order, as ROS applies several ``--params-file`` options. A file that
    gives only some parameters thus means the same live and offline.
    """
    files = [cfg.default_config_path()] + list(params_files)
    merged = {}
    for path in files:
        merged.update(cfg.load_parameters(path, 'washout_filter'))
    return merged


def load_merged_config(params_files=()):
    """:class:`SimulatorConfig` of :func:`load_merged_parameters`."""
    return config_from_parameters(load_merged_parameters(params_files))


def replay(bag, config, washout_position=None, topic=DEFAULT_TOPIC, max_gap_s=DEFAULT_MAX_GAP_S,
           method=None, preview=False):
    """Run the whole chain over the Imu topic of a bag.

    Parameters
    ----------
    bag : str or os.PathLike
        rosbag2 bag folder, its ``metadata.yaml`` or an ``.mcap`` file.
    config : SimulatorConfig
    washout_position : array_like, shape (3,), optional
        m from the CG, vehicle frame; default the configured one.
    topic : str
        ``sensor_msgs/Imu`` topic of the vehicle motion at the CG.
    max_gap_s : float
        Intervals longer than this are reported as gaps (module docstring), s.
    method : str, optional
        Cueing method (default: ``config.method``).
    preview : bool
        The MPC sees the bag's future.

    Returns
    -------
    ReplayResult

    Raises
    ------
    BagError
        The bag cannot be read, lacks the topic, or the topic is not Imu.
    WashoutError
        The core refuses the samples (too few, NaN, stamps not increasing) or the position.
    """
    series = read_imu(bag, topic)
    if len(series.stamp_ns) < 2:
        raise BagError(f'{bag}: topic {topic} has {len(series.stamp_ns)} message(s); the replay '
                       'needs at least 2')
    sim = simulate(config, series.stamp_ns, series.specific_force, series.angular_velocity,
                   washout_position, method, preview)
    return ReplayResult(series.stamp_ns, sim, config, bag, topic, max_gap_s,
                        method or config.method, bool(preview))


def timeseries_columns(occupant_names):
    """Column names of ``timeseries.csv`` (see the module docstring)."""
    cols = ['stamp_ns', 'time_s', *_POSE_COLUMNS, *(f'{leg}_m' for leg in LEG_NAMES)]
    for name in occupant_names:
        for where in _WHERE:
            cols += [f'{name}_{where}_{c}' for c in _SIGNAL_COLUMNS]
    return cols


def timeseries_array(result):
    """Float columns of ``timeseries.csv`` after ``stamp_ns``: shape (N, len(columns) - 1)."""
    sim = result.simulation
    parts = [sim.t[:, None], sim.pose, sim.lengths_m]
    for name in sim.perceived:
        vf, vw, sf, sw = sim.perceived[name]
        parts += [vf, vw, sf, sw]
    return np.hstack(parts)


def metrics(result):
    """The ``metrics.json`` document (a dict of plain numbers, lists and strings)."""
    sim = result.simulation
    cuts = sim.cuts
    n = len(result.stamp_ns)
    kinds = {'translation_scaled': cuts[:, 0] < 1.0, 'rotation_scaled': cuts[:, 1] < 1.0,
             'rate_limited': cuts[:, 2] < 1.0, 'invalid_input': cuts[:, 3] != 0.0}
    any_cut = np.any(np.column_stack(list(kinds.values())), axis=1)
    return {
        'bag': result.bag,
        'topic': result.topic,
        'samples': n,
        'duration_s': float(sim.t[-1]),
        'washout_position_m': [float(v) for v in sim.washout_position_m],
        'method': result.method,
        'prediction': ('preview' if result.preview else 'constant') if result.method == 'mpc'
        else None,
        'fidelity': {name: fid.as_dict() for name, fid in sim.fidelity.items()},
        'actuator_usage': {
            'mean_m': float(np.mean(sim.actuator_usage_m)),
            'max_m': float(np.max(sim.actuator_usage_m)),
            'description': 'sum over the six actuators of |l_i - l_i,neutral|, m (Fig. 8)',
        },
        'limit_cuts': {
            **{f'{k}_samples': int(np.count_nonzero(v)) for k, v in kinds.items()},
            'limited_samples': int(np.count_nonzero(any_cut)),
            'limited_fraction': float(np.mean(any_cut)),
            'limited_share': float(np.mean(any_cut)),
            'min_translation_scale': float(np.min(cuts[:, 0])),
            'min_rotation_scale': float(np.min(cuts[:, 1])),
        },
        'stamp_gaps': result.stamp_gaps(),
        'warnings': warnings_for(sim.fidelity, float(np.mean(any_cut))),
    }


def atomic_write(path, data):
    """Write ``data`` (bytes or str) to ``path`` through a temporary file and ``os.replace``;
    the file's mode follows the umask."""
    path = Path(path)
    if isinstance(data, str):
        data = data.encode('utf-8')
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent)
    try:
        # mkstemp creates 0600; the result is an ordinary file, so it gets the mode open()
        # would give it: 0666 less the umask (0644 under umask 022)
        umask = os.umask(0o022)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)
        with os.fdopen(fd, 'wb') as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


#: Digits after the decimal point in ``timeseries.csv``: 5e-13 in SI units at most (a picometre,
#: a picoradian), far below anything physical, and formatting in a compiled kernel makes the
#: CSV cost a fraction of the replay (``%.17g`` in Python costs twice the whole chain).
CSV_DECIMALS = 12


@numba.njit(cache=True)
def _put_uint(buf, pos, value):
    if value == 0:
        buf[pos] = 48
        return pos + 1
    start = pos
    while value > 0:
        buf[pos] = 48 + value % 10
        value //= 10
        pos += 1
    buf[start:pos] = buf[start:pos][::-1].copy()
    return pos


@numba.njit(cache=True)
def _csv_kernel(stamps, values, decimals):
    """Rows ``stamp,v1,...`` as ASCII bytes; fixed point with ``decimals`` digits, trailing
    zeros dropped. Returns (buffer, length), length -1 if a value is too large for it."""
    n, m = values.shape
    buf = np.empty(n * (22 + m * (23 + decimals)), np.uint8)
    scale = 1
    for _ in range(decimals):
        scale *= 10
    pos = 0
    for i in range(n):
        s = stamps[i]
        if s < 0:
            buf[pos] = 45
            pos += 1
            s = -s
        pos = _put_uint(buf, pos, s)
        for j in range(m):
            buf[pos] = 44
            pos += 1
            v = values[i, j]
            if np.isnan(v):
                buf[pos:pos + 3] = np.array([110, 97, 110], np.uint8)
                pos += 3
                continue
            negative = v < 0
            a = -v if negative else v
            if np.isinf(a):
                if negative:
                    buf[pos] = 45
                    pos += 1
                buf[pos:pos + 3] = np.array([105, 110, 102], np.uint8)
                pos += 3
                continue
            if a >= 9.0e18:
                return buf, -1
            ip = np.int64(np.floor(a))
            digits = np.int64(np.round((a - ip) * scale))
            if digits >= scale:
                ip += 1
                digits -= scale
            if negative and (ip != 0 or digits != 0):
                buf[pos] = 45
                pos += 1
            pos = _put_uint(buf, pos, ip)
            if digits > 0:
                buf[pos] = 46
                pos += 1
                width = decimals
                while digits % 10 == 0:
                    digits //= 10
                    width -= 1
                for k in range(width - 1, -1, -1):
                    buf[pos + k] = 48 + digits % 10
                    digits //= 10
                pos += width
        buf[pos] = 10
        pos += 1
    return buf, pos


def _csv_text(columns, stamp_ns, values):
    values = np.ascontiguousarray(values, dtype=np.float64)
    buf, length = _csv_kernel(np.ascontiguousarray(stamp_ns, dtype=np.int64), values,
                              CSV_DECIMALS)
    if length < 0:   # a value beyond int64 fixed point: Python's formatting, slower
        row_format = '%d,' + ','.join(['%.17g'] * values.shape[1])
        body = ''.join(row_format % (s, *row) + '\n'
                       for s, row in zip(stamp_ns.tolist(), values.tolist()))
        return (','.join(columns) + '\n' + body).encode('ascii')
    return (','.join(columns) + '\n').encode('ascii') + buf[:length].tobytes()


def write_outputs(result, out_dir):
    """Write ``timeseries.csv`` and ``metrics.json`` into ``out_dir`` (created if needed).

    Returns
    -------
    dict
        The metrics written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    columns = timeseries_columns(list(result.simulation.perceived))
    atomic_write(out / 'timeseries.csv',
                 _csv_text(columns, result.stamp_ns, timeseries_array(result)))
    doc = metrics(result)
    atomic_write(out / 'metrics.json', json.dumps(doc, indent=2) + '\n')
    return doc


def _save(fig, path):
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format='png', dpi=110)
    atomic_write(path, buf.getvalue())


def write_plots(result, out_dir):
    """PNG figures in the spirit of the paper's Figs. 5, 7 and 8; returns their paths."""
    import matplotlib

    matplotlib.use('Agg')
    from matplotlib.figure import Figure

    sim = result.simulation
    t = sim.t
    out = Path(out_dir)
    paths = []
    names = list(sim.perceived)

    # the axis that moves most in the vehicle (surge for the paper's Fig. 5 signal, sway for a
    # lane change), picked over all occupants
    f_axis = int(np.argmax(sum(np.var(sim.perceived[n][0], axis=0) for n in names)))
    w_axis = int(np.argmax(sum(np.var(sim.perceived[n][1], axis=0) for n in names)))
    f_label = ('f_x', 'f_y', 'f_z')[f_axis]
    w_label = ('roll rate', 'pitch rate', 'yaw rate')[w_axis]
    fig = Figure(figsize=(9, 3 + 2.5 * len(names)))
    axes = fig.subplots(len(names), 2, squeeze=False)
    for row, name in enumerate(names):
        vf, vw, sf, sw = sim.perceived[name]
        fid = sim.fidelity[name]
        ax = axes[row, 0]
        ax.plot(t, vf[:, f_axis], label='vehicle')
        ax.plot(t, sf[:, f_axis], '--', label='simulator')
        ax.plot(t, sim.still[name][0][:, f_axis], color='grey', linestyle=':',
                label='standing still')
        ax.set_ylabel(f'{name}: perceived {f_label}, m/s^2')
        ax.set_title(f'MSE ratio to standing still {fid.ratio_specific_force:.2f}, corr '
                     f'{fid.correlation_specific_force:+.2f}, delay '
                     f'{1e3 * fid.delay_s[f_axis]:+.0f} ms, false cues '
                     f'{100 * fid.false_cue_share[f_axis]:.0f} %', fontsize=8)
        ax.legend(loc='best', fontsize=8)
        ax = axes[row, 1]
        ax.plot(t, np.degrees(vw[:, w_axis]), label='vehicle')
        ax.plot(t, np.degrees(sw[:, w_axis]), '--', label='simulator')
        ax.axhline(0.0, color='grey', linestyle=':', label='standing still')
        ax.set_ylabel(f'{name}: perceived {w_label}, deg/s')
        ax.set_title(f'MSE ratio {fid.ratio_angular_velocity:.2f}, corr '
                     f'{fid.correlation_angular_velocity:+.2f}, delay '
                     f'{1e3 * fid.delay_s[3 + w_axis]:+.0f} ms, false cues '
                     f'{100 * fid.false_cue_share[3 + w_axis]:.0f} %', fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel('time, s')
    r = sim.washout_position_m
    fig.suptitle(f'Perceived motion (cf. paper Fig. 5), r_w = [{r[0]:.3f}, {r[1]:.3f}, '
                 f'{r[2]:.3f}] m')
    fig.tight_layout()
    paths.append(out / 'fig5_perception.png')
    _save(fig, paths[-1])

    fig = Figure(figsize=(9, 6))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for i, label in enumerate(('x', 'y', 'z')):
        ax1.plot(t, sim.pose[:, i], label=label)
    ax1.set_ylabel('translation, m')
    ax1.legend(loc='best', fontsize=8)
    for i, label in enumerate(('roll', 'pitch', 'yaw')):
        ax2.plot(t, np.degrees(sim.pose[:, 3 + i]), label=label)
    ax2.set_ylabel('rotation, deg')
    ax2.set_xlabel('time, s')
    ax2.legend(loc='best', fontsize=8)
    fig.suptitle('Platform pose after the actuator limits (cf. paper Fig. 7)')
    fig.tight_layout()
    paths.append(out / 'fig7_pose.png')
    _save(fig, paths[-1])

    fig = Figure(figsize=(9, 6))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for i, leg in enumerate(LEG_NAMES):
        ax1.plot(t, sim.lengths_m[:, i], label=leg)
    geometry = result.config.platform
    ax1.axhline(geometry.min_length_m, color='k', lw=0.8, ls=':')
    ax1.axhline(geometry.max_length_m, color='k', lw=0.8, ls=':')
    ax1.set_ylabel('actuator length, m')
    ax1.legend(loc='best', fontsize=7, ncol=3)
    ax2.plot(t, sim.actuator_usage_m)
    ax2.set_ylabel('sum |l_i - l_i,0|, m')
    ax2.set_xlabel('time, s')
    fig.suptitle('Actuator lengths and usage (cf. paper Fig. 8)')
    fig.tight_layout()
    paths.append(out / 'fig8_actuators.png')
    _save(fig, paths[-1])
    return paths


def _parser():
    parser = argparse.ArgumentParser(
        prog='washout_replay',
        description='Run the whole washout chain over a bag offline and write timeseries.csv, '
                    'metrics.json and (with --plots) PNG figures.')
    parser.add_argument('bag', help='rosbag2 bag folder (or its .mcap file)')
    parser.add_argument('--params-file', action='append', default=[], metavar='F',
                        help='ROS 2 parameter file; repeat to layer files, later ones override '
                             '(default: the bundled config/washout.yaml)')
    parser.add_argument('--washout-position', nargs=3, type=float, metavar=('X', 'Y', 'Z'),
                        help='washout position, m from the CG, vehicle frame (default: the '
                             "parameter file's washout_position)")
    parser.add_argument('--method', choices=OFFLINE_METHODS,
                        help="cueing method (default: the parameter file's method, classical); "
                             'optimal: the best any cueing could do with the whole bag known '
                             "(one QP over the bag, the MPC's cost and limits)")
    parser.add_argument('--preview', action='store_true',
                        help="with --method mpc: the MPC sees the bag's future instead of "
                             'holding the present motion over its horizon')
    parser.add_argument('--out', required=True, metavar='DIR', help='output folder')
    parser.add_argument('--plots', action='store_true', help='also write PNG figures')
    parser.add_argument('--topic', default=DEFAULT_TOPIC,
                        help=f'sensor_msgs/Imu topic (default: {DEFAULT_TOPIC})')
    return parser


def main(argv=None):
    """Console script; returns the exit code (0, 1 for an error, 2 for bad options)."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        params = load_merged_parameters(args.params_file)
        max_gap_s = float(params.get('max_gap_s', DEFAULT_MAX_GAP_S))
        config = config_from_parameters(params)
        method = args.method or config.method
        if args.preview and method != 'mpc':
            parser.error('--preview needs --method mpc (or method: mpc in the parameter file)')
        result = replay(args.bag, config, args.washout_position, args.topic, max_gap_s, method,
                        args.preview)
        doc = write_outputs(result, args.out)
        if args.plots:
            write_plots(result, args.out)
    except (BagError, WashoutError) as exc:
        print(f'washout_replay: error: {exc}', file=sys.stderr)
        return 1
    except OSError as exc:
        print(f'washout_replay: error: {exc.filename or args.out}: {exc.strerror}',
              file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('washout_replay: interrupted', file=sys.stderr)
        return 130
    gaps = doc['stamp_gaps']
    if gaps['count']:
        print(f'washout_replay: warning: {gaps["count"]} stamp gap(s) longer than '
              f'{gaps["threshold_s"]:g} s (largest {gaps["largest_s"]:.3g} s, first at '
              f'{gaps["first_starts_s"][0]:.3f} s). The live washout_filter resets its filters '
              'there and inverse_kinematics fades the platform to neutral; this replay does '
              'not, so after a gap it differs from the live graph.', file=sys.stderr)
    fidelity = ', '.join(f'{n}: MSE f {f["mse_specific_force"]:.4g} vs '
                         f'{f["still"]["mse_specific_force"]:.4g} (m/s^2)^2 standing still '
                         f'(ratio {f["ratio_to_still_specific_force"]:.3f}), corr f '
                         f'{f["correlation_specific_force"]:.3f}, delay '
                         f'{1e3 * f["delay_specific_force_s"]:+.0f} ms, false cues '
                         f'{100 * f["false_cue_share_specific_force"]:.1f} %'
                         for n, f in doc['fidelity'].items())
    how = method + (' with preview' if args.preview else '')
    print(f'washout_replay: {how}; {doc["samples"]} samples, {doc["duration_s"]:.2f} s; r_w = '
          f'{doc["washout_position_m"]} m; usage {doc["actuator_usage"]["mean_m"]:.4f} m; '
          f'limited {100 * doc["limit_cuts"]["limited_share"]:.1f} %; {fidelity}; '
          f'wrote {args.out}')
    for warning in doc['warnings']:
        print(f'washout_replay: warning: {warning}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
