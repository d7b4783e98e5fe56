"""``twin_node``: sim_node and monitor_node composed in one process (``valvetrain-twin demo --composed``).

The two nodes are the same classes as the stand-alone ``sim_node`` and ``monitor_node`` (names,
parameters, topics, diagnostics and events unchanged, still real DDS to the recorder and to every
outside tool), spun by one executor. The one difference: the monitor gets sim_node's sample blocks
by a direct call as they are published, instead of subscribing ``valvetrain/samples``, so that the
200-a-second stream is not received, deserialised and woken for a second time (docs/benchmarks.md
§7: per message, a wake-up costs more than the physics). A params file with ``sim_node:`` and
``monitor_node:`` sections (config/twin.yaml) configures both.

    twin_node --ros-args --params-file config/twin.yaml
"""

from __future__ import annotations

import sys

from .common import run_nodes


def _nodes() -> list:
    from .monitor_node import MonitorNode
    from .sim_node import SimNode

    mon = MonitorNode(samples_in_process=True)   # first: up before sim_node subscribes the crank
    sim = SimNode()
    sim.block_sinks.append(mon.feed_block)
    return [sim, mon]


def main(args: list[str] | None = None) -> int:
    return run_nodes(_nodes, args=args, name="twin_node")


if __name__ == "__main__":
    sys.exit(main())
