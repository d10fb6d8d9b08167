"""One loader for ``config/*.yaml``, shared by the live nodes and the offline tools.

The files are ROS 2 parameter files (``--params-file``): a node name or ``/**``, then
``ros__parameters``, then nested groups. :func:`load_parameters` flattens them into the dotted
names a node declares (``translation.scale``), so a node builds its core objects from its
declared parameters with the same functions (:func:`washout_parameters`) that the offline tools
apply to the file.
"""

import os

import numpy as np
import yaml

from washout_ros.core.errors import ConfigError
from washout_ros.core.mpc import MpcParameters
from washout_ros.core.washout import WashoutParameters

__all__ = ['load_parameters', 'flatten', 'washout_parameters', 'WASHOUT_PARAMETER_NAMES',
           'washout_position', 'default_config_path', 'platform_geometry', 'occupants',
           'platform_centre', 'PLATFORM_PARAMETER_NAMES', 'MPC_PARAMETER_NAMES', 'METHODS',
           'OFFLINE_METHODS',
           'mpc_parameters', 'cueing_method']

# ROS parameter name -> WashoutParameters field
WASHOUT_PARAMETER_NAMES = {
    'translation.scale': 'translation_scale',
    'translation.cutoff_rad_s': 'translation_cutoff_rad_s',
    'translation.damping_ratio': 'translation_damping_ratio',
    'translation.break_rad_s': 'translation_break_rad_s',
    'translation.limit_m_s2': 'translation_limit',
    'tilt.cutoff_rad_s': 'tilt_cutoff_rad_s',
    'tilt.damping_ratio': 'tilt_damping_ratio',
    'tilt.max_angle_rad': 'tilt_max_angle_rad',
    'tilt.max_rate_rad_s': 'tilt_max_rate_rad_s',
    'tilt.scale': 'tilt_scale',
    'tilt.max_acceleration_rad_s2': 'tilt_max_acceleration_rad_s2',
    'rotation.scale': 'rotation_scale',
    'rotation.cutoff_rad_s': 'rotation_cutoff_rad_s',
    'rotation.damping_ratio': 'rotation_damping_ratio',
    'rotation.limit_rad_s': 'rotation_limit',
    'transfer.angular_acceleration_cutoff_hz': 'angular_acceleration_cutoff_hz',
    'gravity_m_s2': 'gravity_m_s2',
    'gravity_mode': 'gravity_mode',
    'pivot_mode': 'pivot_mode',
}


#: Cueing methods of ``washout_filter`` (parameter ``method``); the first is the default.
METHODS = ('classical', 'mpc')
#: Methods of the offline tools: also ``optimal``, the bound with the whole motion known.
OFFLINE_METHODS = METHODS + ('optimal',)

# ROS parameter name -> MpcParameters field
MPC_PARAMETER_NAMES = {
    'mpc.control_period_s': 'control_period_s',
    'mpc.horizon_s': 'horizon_s',
    'mpc.horizon_steps': 'horizon_steps',
    'mpc.fine_steps': 'fine_steps',
    'mpc.weight.specific_force': 'weight_specific_force',
    'mpc.weight.angular_velocity': 'weight_angular_velocity',
    'mpc.weight.position': 'weight_position',
    'mpc.weight.velocity': 'weight_velocity',
    'mpc.weight.acceleration': 'weight_acceleration',
    'mpc.weight.jerk': 'weight_jerk',
    'mpc.prediction_cutoff_hz': 'prediction_cutoff_hz',
    'mpc.prediction_decay_s': 'prediction_decay_s',
    'mpc.prediction_persistence_s': 'prediction_persistence_s',
    'mpc.prediction_persistence_share': 'prediction_persistence_share',
    'mpc.prediction_age_gain': 'prediction_age_gain',
    'mpc.prediction_age_onset_s': 'prediction_age_onset_s',
    'mpc.terminal_weight': 'terminal_weight',
    'mpc.split_hz': 'split_hz',
    'mpc.budget_s': 'budget_s',
    'mpc.length_margin_m': 'length_margin_m',
    'mpc.rate_margin': 'rate_margin',
    'mpc.max_iter': 'max_iter',
    'mpc.head_position_m': 'head_position_m',
}


def mpc_parameters(params, base=None):
    """:class:`~washout_ros.core.mpc.MpcParameters` from flattened parameters (missing names
    keep ``base``)."""
    return _replaced(base if base is not None else MpcParameters(), MPC_PARAMETER_NAMES,
                     params)


def cueing_method(params, default='classical'):
    """The ``method`` parameter: one of :data:`METHODS`."""
    method = params.get('method', default)
    if method not in METHODS:
        raise ConfigError(f'method must be one of {", ".join(METHODS)}, got {method!r}')
    return method


def default_config_path(name='washout.yaml'):
    """The bundled ``config/<name>``: installed share directory, else the source tree."""
    try:
        from ament_index_python.packages import get_package_share_directory
        path = os.path.join(get_package_share_directory('washout_ros'), 'config', name)
        if os.path.exists(path):
            return path
    except Exception:  # noqa: BLE001 - not installed through colcon / ament index absent
        pass
    here = os.path.dirname(os.path.abspath(__file__))
    for candidate in (os.path.join(here, '..', '..', 'config', name),
                      os.path.join(here, '..', '..', '..', '..', '..', 'share', 'washout_ros',
                                   'config', name)):
        if os.path.exists(candidate):
            return os.path.normpath(candidate)
    raise ConfigError(f'bundled config {name!r} not found; pass --params-file with a path')


def flatten(tree, prefix=''):
    """Nested dict -> ``{'group.sub.name': value}`` (ROS parameter naming)."""
    out = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            out.update(flatten(value, name + '.'))
        else:
            out[name] = value
    return out


def load_parameters(path, node_name=None):
    """Parameters of a ROS 2 parameter file, flattened.

    Sections apply in the order ROS applies them: ``/**`` first, then the node's own section
    (``node_name`` or ``/node_name``), which overrides.

    Raises
    ------
    ConfigError
        File missing or unreadable, malformed YAML, or no ``ros__parameters`` section.
    """
    try:
        with open(path, encoding='utf-8') as fh:
            doc = yaml.safe_load(fh)
    except FileNotFoundError:
        raise ConfigError(f'config file {path} does not exist; check the path') from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f'cannot read config file {path}: {exc}') from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        raise ConfigError(f'config file {path} is not valid YAML{where}; fix the syntax') \
            from None
    if not isinstance(doc, dict):
        raise ConfigError(f'config file {path} must map node names to ros__parameters')
    names = ['/**', '**']
    if node_name:
        names += [node_name, '/' + node_name.lstrip('/')]
    params = {}
    found = False
    for section in names:
        body = doc.get(section)
        if isinstance(body, dict) and isinstance(body.get('ros__parameters'), dict):
            params.update(flatten(body['ros__parameters']))
            found = True
    if not found:
        raise ConfigError(f'config file {path} has no "/**: ros__parameters:" section'
                          + (f' and none for node {node_name!r}' if node_name else ''))
    return params


def _replaced(base, names, params):
    """``base`` with the fields of the ROS parameters ``names`` (name -> field) that
    ``params`` gives; a ConfigError names the ROS parameter, not the dataclass field."""
    changes = {field: params[name] for name, field in names.items() if name in params}
    try:
        return base.replace(**changes)
    except ConfigError as exc:
        msg = str(exc)
        for name, field in names.items():
            msg = msg.replace(field, name)
        raise ConfigError(msg) from None


def washout_parameters(params, base=None):
    """:class:`WashoutParameters` from flattened parameters (missing names keep ``base``)."""
    return _replaced(base if base is not None else WashoutParameters(),
                     WASHOUT_PARAMETER_NAMES, params)


def washout_position(params, default=(0.0, 0.0, 0.0)):
    """The ``washout_position`` parameter: (3,) metres, vehicle frame, from the CG."""
    value = params.get('washout_position', default)
    r = np.array(value, dtype=float).reshape(-1) if np.size(value) else np.zeros(0)
    if r.shape != (3,) or not np.all(np.isfinite(r)):
        raise ConfigError('washout_position must be three finite numbers [x, y, z] in metres, '
                          f'got {value!r}')
    return r


# ROS parameter name -> PlatformGeometry.from_radii argument
PLATFORM_PARAMETER_NAMES = {
    'platform.base_radius_m': 'base_radius_m',
    'platform.base_joint_spacing_rad': 'base_joint_spacing_rad',
    'platform.platform_radius_m': 'platform_radius_m',
    'platform.platform_joint_spacing_rad': 'platform_joint_spacing_rad',
    'platform.neutral_height_m': 'neutral_height_m',
    'platform.min_length_m': 'min_length_m',
    'platform.max_length_m': 'max_length_m',
    'platform.max_rate_m_s': 'max_rate_m_s',
}


def platform_geometry(params):
    """:class:`~washout_ros.core.platform.PlatformGeometry` from ``platform.*`` parameters.

    Either all of :data:`PLATFORM_PARAMETER_NAMES` (the semi-regular hexagon of
    ``PlatformGeometry.from_radii``), or explicit ``platform.base_joints_m`` and
    ``platform.platform_joints_m`` (18 numbers each, leg by leg x, y, z) with the four scalar
    limits; none of them: ``PlatformGeometry.default()``.
    """
    from washout_ros.core.platform import PlatformGeometry
    scalars = ('neutral_height_m', 'min_length_m', 'max_length_m', 'max_rate_m_s')
    if 'platform.base_joints_m' in params or 'platform.platform_joints_m' in params:
        missing = [n for n in ('platform.base_joints_m', 'platform.platform_joints_m')
                   + tuple('platform.' + s for s in scalars) if n not in params]
        if missing:
            raise ConfigError(f'explicit platform joints also need {", ".join(missing)}')
        try:
            joints = [np.array(params[n], dtype=float).reshape(6, 3)
                      for n in ('platform.base_joints_m', 'platform.platform_joints_m')]
        except (TypeError, ValueError):
            raise ConfigError('platform.base_joints_m and platform.platform_joints_m must be '
                              '18 numbers each (x, y, z of leg_1 ... leg_6)') from None
        return PlatformGeometry(*joints, *(params['platform.' + s] for s in scalars))
    given = [n for n in PLATFORM_PARAMETER_NAMES if n in params]
    if not given:
        return PlatformGeometry.default()
    missing = [n for n in PLATFORM_PARAMETER_NAMES if n not in params]
    if missing:
        raise ConfigError(f'platform geometry is incomplete: also give {", ".join(missing)}')
    try:
        values = {arg: float(params[n]) for n, arg in PLATFORM_PARAMETER_NAMES.items()}
    except (TypeError, ValueError):
        raise ConfigError('platform.* values must be numbers') from None
    return PlatformGeometry.from_radii(**values)


def occupants(params):
    """Occupants from ``occupants.names`` and ``occupants.<name>.role`` / ``.head_position_m``."""
    from washout_ros.core.perception import Occupant
    names = params.get('occupants.names')
    if not names:
        raise ConfigError('no occupants: give occupants.names, e.g. [driver], and '
                          'occupants.driver.head_position_m')
    if isinstance(names, str):
        names = [names]
    out = []
    for name in names:
        pos = params.get(f'occupants.{name}.head_position_m')
        if pos is None:
            raise ConfigError(f'occupant {name!r} has no occupants.{name}.head_position_m '
                              '(metres from the upper platform centre)')
        out.append(Occupant(str(name), params.get(f'occupants.{name}.role', 'crew'), pos))
    return tuple(out)


def platform_centre(params):
    """``cabin.platform_centre_m``: the vehicle point (from the CG) of the platform centre."""
    value = params.get('cabin.platform_centre_m', (0.0, 0.0, 0.0))
    r = np.array(value, dtype=float).reshape(-1) if np.size(value) else np.zeros(0)
    if r.shape != (3,) or not np.all(np.isfinite(r)):
        raise ConfigError('cabin.platform_centre_m must be three finite numbers [x, y, z] in '
                          f'metres from the vehicle CG, got {value!r}')
    return r
