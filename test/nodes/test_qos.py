"""qos: the one latched profile (transient-local like /tf_static), defined once."""

import re
from pathlib import Path

from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

from dhc_ros.nodes.qos import LATCHED

ROOT = Path(__file__).resolve().parents[2]


def test_latched_is_reliable_transient_local_depth_one():
    assert LATCHED.reliability == ReliabilityPolicy.RELIABLE
    assert LATCHED.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert LATCHED.history == HistoryPolicy.KEEP_LAST and LATCHED.depth == 1


def test_no_other_module_defines_a_latched_profile_of_its_own():
    fixed = re.compile(r'durability=DurabilityPolicy\.TRANSIENT_LOCAL\s*\)')
    found = [str(p.relative_to(ROOT)) for folder in ('dhc_ros', 'test') for p in (ROOT / folder).rglob('*.py')
             if fixed.search(p.read_text())]
    assert found == ['dhc_ros/nodes/qos.py']
