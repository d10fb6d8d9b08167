"""docs/foxglove/washout_ros.json: a Foxglove layout that shows what the graph publishes.

Checked without Foxglove: the JSON loads, every panel of the layout tree is configured,
every topic it plots is one the graph publishes (relative names at the root namespace), the
occupants are the SPAAG crew of ``config/spaag.yaml`` (the driver is also
``config/washout.yaml``'s one occupant), and the length plot spans the bundled actuator limits.
"""

import json
import os

from washout_ros.core import config as cfg

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LAYOUT = os.path.join(ROOT, 'docs', 'foxglove', 'washout_ros.json')


def _leaves(tree):
    if isinstance(tree, str):
        return [tree]
    return _leaves(tree['first']) + _leaves(tree['second'])


def test_layout_panels_topics_occupants_and_limits():
    with open(LAYOUT, encoding='utf-8') as fh:
        layout = json.load(fh)
    panels = _leaves(layout['layout'])
    assert sorted(panels) == sorted(layout['configById'])
    crew = cfg.load_parameters(os.path.join(ROOT, 'config', 'spaag.yaml'))['occupants.names']
    single = cfg.load_parameters(cfg.default_config_path())
    assert single['occupants.names'][0] in crew
    topics = {'/vehicle/imu', '/platform/joint_states', '/platform/markers', '/diagnostics'}
    topics |= {f'/sensation/{o}/{side}' for o in crew for side in ('vehicle', 'simulator')}
    plotted = set()
    for panel, conf in layout['configById'].items():
        for path in conf.get('paths', []):
            plotted.add(path['value'].split('.')[0])
        plotted |= set(conf.get('topics', {}))
        if 'topicPath' in conf:
            plotted.add(conf['topicPath'])
    assert plotted <= topics, plotted - topics
    assert {f'/sensation/{o}/simulator' for o in crew} <= plotted
    assert '/platform/markers' in layout['configById']['3D!platform']['topics']
    lengths = layout['configById']['Plot!actuator_lengths']
    assert lengths['minYValue'] == single['platform.min_length_m']
    assert lengths['maxYValue'] == single['platform.max_length_m']
    assert f'{single["platform.min_length_m"]:.2f} .. {single["platform.max_length_m"]:.2f} m' \
        in lengths['title']
