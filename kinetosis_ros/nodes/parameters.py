"""ROS parameters of the kinetosis_ros nodes: declared with descriptors (description, range)."""
from __future__ import annotations


def declare(node, name, default, description, *, low=None, high=None, step=None, read_only=False):
    """Declare a ROS parameter with a descriptor (description, optional numeric range).

    Returns the parameter value (after --params-file / -p overrides).
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    if low is not None and high is not None:
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                                     step=int(step or 0))]
        elif isinstance(default, float):
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(low), to_value=float(high), step=float(step or 0.0))]
    return node.declare_parameter(name, default, descriptor).value
