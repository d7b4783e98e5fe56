"""``twin_node``: sim_node and monitor_node composed in one process (``valvetrain-twin demo --composed``).

The two nodes are the same classes as the stand-alone ``sim_node`` and ``monitor_node`` (names,
parameters, topics, diagnostics and events unchanged, still real DDS to the recorder and to every
outside tool), spun by one executor. The differences: the monitor gets sim_node's samples by a
direct call after every crank message, instead of subscribing ``valvetrain/samples``, so that the
stream is not received, deserialised and woken for a second time (docs/benchmarks.md §7: per
message, a wake-up costs more than the physics); and as the monitor no longer waits for the DDS
blocks, sim_node sends them every second crank message (``publish_every_messages``: 2 here, 1
standalone), which halves the blocks every subscriber (the recorder, outside tools) takes. A params file with ``sim_node:`` and
``monitor_node:`` sections (config/twin.yaml) configures both.

    twin_node --ros-args --params-file config/twin.yaml
    twin_node --record --ros-args --params-file config/twin.yaml -p output:=bags/run1

Camshaft mode (``-p camshaft_config:=… -p camshaft_mode:=true``, ``demo --camshaft --composed``): the monitor
gets every lobe's rows in the process (:meth:`MonitorNode.feed_camshaft_block`), the recorder the
``camshaft/samples`` bytes.

``--record``: the recorder too (the ``recorder`` node, its parameters as ``recorder_node``'s), fed
sim_node's crank batches and blocks as bytes in the process (one take of each crank message, each
block serialised once, no DDS hop); the other topics it subscribes as always. Only ``crank_readings``
comes in process: a ``crank_angle`` input is recorded over DDS. The bag itself is written by a child
process fed through a pipe (:mod:`valvetrain_twin.record.writer_proc`; ``-p writer:=thread`` for the
writer thread of before): a writer thread here took the GIL from the dynamics, which on a quarter of a
core raised the p99 latency several-fold (docs/benchmarks.md §7k).
"""

from __future__ import annotations

import sys

from .common import run_nodes


def _nodes(record: bool = False) -> list:
    from ..contract import CAMSHAFT_CHANNELS, CAMSHAFT_SAMPLES
    from ..errors import ConfigError
    from ..live_camshaft import lobe_major
    from .monitor_node import MonitorNode
    from .sim_node import SimNode

    mon = MonitorNode(samples_in_process=True)   # first: up before sim_node subscribes the crank
    sim = SimNode(publish_every_default=2)   # blocks every 2nd message; the monitor gets each one
    samples_topic = "valvetrain/samples"
    if sim.camshaft_file:    # camshaft mode: the flat rows, every lobe, to the monitor's per lobe path
        if not mon.camshaft:
            raise ConfigError("twin_node: sim_node's camshaft_config needs monitor_node's camshaft_mode:=true",
                              "add -p camshaft_mode:=true (both nodes read the same parameters)")
        names, n_lobes = list(sim.stepper.lobe_names), sim.stepper.n_lobes
        sim.add_block_sink(lambda rows: mon.feed_camshaft_block(lobe_major(rows, n_lobes), names, CAMSHAFT_CHANNELS))
        samples_topic = CAMSHAFT_SAMPLES
    elif mon.camshaft:
        raise ConfigError("twin_node: monitor_node's camshaft_mode needs sim_node's camshaft_config",
                          "give -p camshaft_config:=config/camshaft/dmu_qsk19.yaml, or leave camshaft_mode out")
    else:
        sim.add_block_sink(mon.feed_block)
    if not record:
        return [sim, mon]
    from .recorder_node import Recorder

    direct = ("crank_readings", samples_topic)
    rec = Recorder(in_process=direct, writer_default="process")   # the bag written by a child: no thread here
    for topic in direct:    # sim_node's published samples bytes are its raw sink "valvetrain/samples" in both modes
        key = "valvetrain/samples" if topic == samples_topic else topic
        sim.raw_sinks[key].append(lambda data, _t=topic: rec.feed_raw(_t, data))
    return [sim, mon, rec]       # shut down in this order: the recorder keeps sim_node's last block


def main(args: list[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    head = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    record = "--record" in head
    if record:
        argv.remove("--record")
        # the bag is written by a child process (recorder writer:=process); with writer:=thread the writer
        # thread shares the GIL with the executor thread: hand it over within 0.5 ms (default 5 ms) so that
        # a writer busy with a chunk never holds the dynamics back for long
        sys.setswitchinterval(5e-4)
    return run_nodes(lambda: _nodes(record), args=argv, name="twin_node")


if __name__ == "__main__":
    sys.exit(main())
