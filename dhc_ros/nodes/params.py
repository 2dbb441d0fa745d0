"""Parameter declaration helpers shared by the nodes (descriptors with ranges, read once)."""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node

__all__ = ['declare', 'values']


def declare(node: Node, name: str, default, description: str, *, low=None, high=None,
            read_only: bool = False, choices=None):
    """Declare one parameter with a descriptor (description, range, read-only).

    A float range is [low, high] with step 0 (continuous); an int range likewise. `choices`
    is appended to the description for string parameters (validated by the node).
    """
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if choices:
        desc.additional_constraints = 'one of: ' + ', '.join(choices)
    if low is not None or high is not None:
        if isinstance(default, bool):
            raise ValueError(f'{name}: a bool parameter has no range')
        if isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(-1e300 if low is None else low),
                to_value=float(1e300 if high is None else high), step=0.0)]
        elif isinstance(default, int):
            desc.integer_range = [IntegerRange(
                from_value=int(-(2**62) if low is None else low),
                to_value=int(2**62 if high is None else high), step=1)]
    return node.declare_parameter(name, default, desc)


def values(node: Node, names) -> dict:
    """Current values of the named parameters, as plain Python values."""
    return {n: node.get_parameter(n).value for n in names}
