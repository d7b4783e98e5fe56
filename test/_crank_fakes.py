"""A crank_publisher driven by hand: a fake publisher and a fake clock (no DDS traffic, no wall time),
shared by the tests of its grid, catch-up and batches."""

from __future__ import annotations


class FakePub:
    """Stands in for the node's publishers: keeps ``keep(message)`` of every publish."""

    def __init__(self, keep=lambda m: m):
        self.msgs = []
        self._keep = keep

    def publish(self, m):
        self.msgs.append(self._keep(m))

    def get_subscription_count(self):
        return 1


class FakeClock:
    """``time`` for the node module: ``monotonic()`` returns ``t`` (set it), ``time_ns()`` a fixed epoch."""

    EPOCH_NS = 1_700_000_000_000_000_000
    t = 100.0

    def monotonic(self):
        return self.t

    def time_ns(self):
        return self.EPOCH_NS


def hand_driven_crank(ctx, params: dict):
    """A CrankPublisher in ``ctx`` whose encoder thread is stopped (it waits for subscribers, so it
    never published): the test calls ``_tick`` itself. ``wait_for_subscribers`` 5 unless given."""
    from rclpy.parameter import Parameter

    from valvetrain_twin.ros import crank_publisher as mod

    params = {"wait_for_subscribers": 5, "wait_timeout_s": 3600.0, "publish_clock": False, **params}
    node = mod.CrankPublisher(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    node._stop.set()
    node._thread.join(5)
    assert not node._thread.is_alive() and node.published == 0
    return node
