"""The nodes' parameters through rclpy: the tables' ranges hold at start and through the service.

For every bounded parameter, its bounds and the values just outside are accepted or refused the
same way when the node starts with them, when they are set on a running node, and by the
ROS-free settings builder that `dhc bag process` uses.
"""

import copy
from pathlib import Path

import pytest
import yaml
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter
from rclpy_harness import Harness

from dhc_ros.nodes.controller_node import ControllerNode
from dhc_ros.nodes.sim_node import SimNode
from dhc_ros.nodes.tracker_node import TrackerNode
from dhc_ros.params import controller_params, sim_params, tracker_params

CONFIG = Path(__file__).resolve().parents[2] / 'config'
NODES = {
    'controller_node': (ControllerNode, controller_params.TABLE, controller_params.ControllerSettings,
                        'controller'),
    'tracker_node': (TrackerNode, tracker_params.TABLE, tracker_params.TrackerSettings, 'tracker'),
    'sim_node': (SimNode, sim_params.TABLE, sim_params.SimSettings, 'sim'),
}


# Bounds that a rule between parameters refuses with the other parameters at their defaults:
# (node, parameter at its bound) -> what the refusal says.
CROSS_RULES = {
    ('controller_node', 'min_denominator'): 'denominators of all four solutions',
    ('tracker_node', 'min_goal_features'): 'goal_corners must be >= min_goal_features',
    ('tracker_node', 'goal_corners'): 'goal_corners must be >= min_goal_features',
    ('tracker_node', 'min_tracks'): 'max_tracks must be >= min_tracks',
    ('tracker_node', 'max_tracks'): 'max_tracks must be >= min_tracks',
    ('tracker_node', 'anchor_corners'): 'anchor_corners must be >= min_tracks',
}


def probes(p):
    """Values at and just beyond a parameter's bounds, or past its choices or length."""
    if p.choices:
        return [p.choices[-1], 'not_a_choice']
    if p.is_array:
        if p.length is None:
            return []
        return [list(p.default)[:-1], list(p.default) + list(p.default)[:1]]
    if p.type == 'double':
        out = []
        for bound, sign in ((p.low, -1), (p.high, 1)):
            if bound is not None:
                out += [float(bound), float(bound) + sign * max(abs(bound) * 1e-3, 1e-3)]
        return out
    if p.type == 'integer':
        out = []
        if p.low is not None:
            out += [p.low, p.low - 1] + ([p.low + 1] if p.step > 1 else [])
        if p.high is not None:
            out += [p.high, p.high + 1]
        return out
    return []


def offline_refusal(settings_cls, table, name, value) -> str | None:
    try:
        settings_cls.from_parameters({**table.defaults(), name: value})
    except ValueError as exc:
        return str(exc)
    return None


def starts_with(h, node_cls, name, value) -> bool:
    try:
        node = node_cls(context=h.context, parameter_overrides=[Parameter(name, value=value)])
    except (ValueError, ParameterException):
        return False
    node.destroy_node()
    return True


@pytest.mark.parametrize('node_name', NODES)
def test_bounds_are_the_same_at_start_through_the_service_and_offline(node_name):
    node_cls, table, settings_cls, _ = NODES[node_name]
    h = Harness()
    try:
        live = h.add(node_cls(context=h.context), spin=False)
        mismatches, probed = [], 0
        for p in table.params:
            for value in probes(p):
                probed += 1
                refusal = offline_refusal(settings_cls, table, p.name, value)
                want = refusal is None
                at_start = starts_with(h, node_cls, p.name, value)
                outcome = {'offline': want, 'start': at_start}
                if not p.read_only:
                    res = live.set_parameters([Parameter(p.name, value=value)])[0]
                    outcome['service'] = res.successful
                    if res.successful:  # back to the default for the next probe
                        assert live.set_parameters([Parameter(p.name, value=copy.copy(
                            list(p.default) if p.is_array else p.default))])[0].successful
                if len(set(outcome.values())) > 1:
                    mismatches.append((p.name, value, outcome))
                # A range is what validation accepts: a bound is refused only by a known rule
                # between parameters.
                if p.type in ('double', 'integer') and value in (p.low, p.high) and refusal:
                    assert CROSS_RULES.get((node_name, p.name), '<none>') in refusal, (p.name, value, refusal)
        assert probed > 10
        assert mismatches == []
    finally:
        h.close()


@pytest.mark.parametrize('node_name', NODES)
def test_shipped_file_applies_under_a_namespace_and_a_new_name(node_name, tmp_path):
    node_cls, table, _, stem = NODES[node_name]
    doc = yaml.safe_load((CONFIG / f'{stem}.yaml').read_text())
    # A changed copy of the shipped file: the defaults alone would pass if the file were ignored.
    values = doc['/**']['ros__parameters']
    changed = {'controller_node': ('c1', -0.25), 'tracker_node': ('min_inliers', 30),
               'sim_node': ('camera_rate', 15.0)}[node_name]
    values[changed[0]] = changed[1]
    f = tmp_path / f'{stem}.yaml'
    f.write_text(yaml.safe_dump(doc))
    h = Harness()
    try:
        node = h.add(node_cls(context=h.context, cli_args=[
            '--ros-args', '-r', '__ns:=/robot1', '-r', f'__node:=front_{stem}', '--params-file', str(f)]),
            spin=False)
        assert node.get_fully_qualified_name() == f'/robot1/front_{stem}'
        assert node.get_parameter(changed[0]).value == changed[1]
        for name in table.names:
            got = node.get_parameter(name).value
            assert (list(got) if isinstance(got, (list, tuple)) or hasattr(got, 'tolist') else got) == \
                values[name], name
    finally:
        h.close()
