"""The nodes' ticks (valvetrain_twin/ros/ticks.py): periodic callbacks run by spin_until instead of rclpy
timers, with a real rclpy context and EventsExecutor in this process."""

from __future__ import annotations

import threading
import time

import pytest

rclpy = pytest.importorskip("rclpy")


@pytest.fixture
def ctx(ros_env):
    from rclpy.context import Context

    c = Context()
    rclpy.init(context=c)
    yield c
    rclpy.shutdown(context=c)


def _executor(ctx, node):
    from valvetrain_twin.ros.common import make_executor

    ex = make_executor()
    try:
        ex = type(ex)(context=ctx)
    except TypeError:
        pass
    ex.add_node(node)
    return ex


def test_ticks_run_at_their_period_inside_soft_ticks(ctx):
    from valvetrain_twin.ros.common import spin_until
    from valvetrain_twin.ros.ticks import create_tick, soft_ticks

    node = rclpy.create_node("tick_probe", context=ctx)
    try:
        hits: list[float] = []
        with soft_ticks():
            tick = create_tick(node, 0.01, lambda: hits.append(time.monotonic()))
        assert tick.timer is None                       # a tick of the loop, no rclpy timer
        assert node.timers == [] or len(list(node.timers)) == 0
        ex = _executor(ctx, node)
        t0 = time.monotonic()
        assert spin_until(ex, stop=lambda: len(hits) >= 50, timeout=30.0, context=ctx)
        span = hits[-1] - hits[0]
        # 49 periods of 10 ms: never faster than the period (a busy machine may make them later)
        assert span >= 49 * 0.01 * 0.95, span
        assert min(b - a for a, b in zip(hits, hits[1:])) >= 0.0
        assert hits[0] - t0 >= 0.009                    # the first one period after creation
    finally:
        node.destroy_node()


def test_tick_outside_soft_ticks_is_an_rclpy_timer(ctx):
    """A node built outside run_node (spun by someone else's executor) gets a real timer."""
    from rclpy.executors import SingleThreadedExecutor

    from valvetrain_twin.ros.ticks import create_tick

    node = rclpy.create_node("tick_timer_probe", context=ctx)
    try:
        hits: list[float] = []
        tick = create_tick(node, 0.01, lambda: hits.append(time.monotonic()))
        assert tick.timer is not None
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        end = time.monotonic() + 30.0
        while len(hits) < 5 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)          # plain rclpy spinning, not spin_until
        assert len(hits) >= 5
    finally:
        node.destroy_node()


def test_poke_runs_a_slow_tick_at_the_next_turn(ctx):
    """poke() from another thread: a 10 s tick runs within the loop's 50 ms period, not 10 s later."""
    from valvetrain_twin.ros.common import spin_until
    from valvetrain_twin.ros.ticks import create_tick, soft_ticks

    node = rclpy.create_node("tick_poke_probe", context=ctx)
    try:
        hits: list[float] = []
        with soft_ticks():
            tick = create_tick(node, 10.0, lambda: hits.append(time.monotonic()))
        ex = _executor(ctx, node)
        poked = []

        def poke():
            poked.append(time.monotonic())
            tick.poke()

        threading.Timer(0.3, poke).start()
        assert spin_until(ex, stop=lambda: bool(hits), timeout=8.0, context=ctx)
        assert hits[0] >= poked[0]
        assert hits[0] - poked[0] < 2.0          # 50 ms on an idle machine; 10 s without the poke
    finally:
        node.destroy_node()


def test_a_backlog_of_messages_does_not_starve_ticks(ctx):
    """Messages arriving faster than they are handled: the tick still runs between callbacks."""
    from std_msgs.msg import Float64

    from valvetrain_twin.ros.common import qos_profile, spin_until
    from valvetrain_twin.ros.ticks import create_tick, soft_ticks

    node = rclpy.create_node("tick_backlog_probe", context=ctx)
    pub_node = rclpy.create_node("tick_backlog_pub", context=ctx)
    try:
        hits: list[float] = []
        got = [0]

        def slow(_msg):
            got[0] += 1
            time.sleep(0.002)                     # slower than the publisher below

        with soft_ticks():
            create_tick(node, 0.05, lambda: hits.append(time.monotonic()))
        node.create_subscription(Float64, "tick_backlog", slow, qos_profile("sensor"))
        pub = pub_node.create_publisher(Float64, "tick_backlog", qos_profile("sensor"))
        ex = _executor(ctx, node)
        stop = threading.Event()

        def flood():
            m = Float64()
            while not stop.is_set():
                pub.publish(m)
                time.sleep(0.0005)

        th = threading.Thread(target=flood, daemon=True)
        th.start()
        try:
            spin_until(ex, stop=lambda: got[0] >= 300, timeout=30.0, context=ctx)
        finally:
            stop.set()
            th.join(2)
        assert got[0] >= 300
        assert len(hits) >= 5, (len(hits), got[0])      # ≥ 0.6 s of callbacks: ≥ 5 of 12 ticks ran
    finally:
        pub_node.destroy_node()
        node.destroy_node()


def test_a_tick_set_at_a_time_runs_then_and_not_at_its_period(ctx):
    """Tick.at (sim_node's tail flush as an alarm): a 10 ms tick pushed 0.3 s ahead does not run in between
    (the loop is not woken at its period: ~0.1 ms of CPU a wake-up), and runs once that time has come."""
    from valvetrain_twin.ros.common import spin_until
    from valvetrain_twin.ros.ticks import create_tick, soft_ticks

    node = rclpy.create_node("tick_at_probe", context=ctx)
    try:
        hits: list[float] = []
        with soft_ticks():
            tick = create_tick(node, 0.01, lambda: hits.append(time.monotonic()))
        ex = _executor(ctx, node)
        t0 = time.monotonic()
        tick.at(t0 + 0.3)
        assert spin_until(ex, stop=lambda: bool(hits), timeout=30.0, context=ctx)
        assert hits[0] - t0 >= 0.3 - 1e-6
    finally:
        node.destroy_node()


def test_block_batcher_due_at_is_the_first_rows_wait():
    import numpy as np

    from valvetrain_twin.sim_config import BlockBatcher

    b = BlockBatcher(1000, 5000, 0.05)
    assert b.due_at() == float("inf")
    b.add(np.zeros((10, 14)), 100.0)
    assert b.due_at() == pytest.approx(100.05, abs=1e-5) and not b.due(100.04) and b.due(b.due_at())
    b.flush()
    assert b.due_at() == float("inf")
