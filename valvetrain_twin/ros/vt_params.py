"""Re-export of :mod:`valvetrain_twin.vt_params` (ROS-free, beside sim_config that uses it), for sim_node."""

from ..vt_params import (  # noqa: F401 - re-exported
    EVENT_KEYS,
    UNIT_KEYS,
    Leaf,
    describe_leaves,
    descriptor,
    leaf_of,
    leaves_of,
    numeric_leaves,
    paths_touched_by,
    schema_field,
    under,
    unit_of,
    with_values,
)
