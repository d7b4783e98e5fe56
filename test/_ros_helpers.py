"""Helpers of the cross-process ROS tests (crank / sim / demo): spawn nodes, collect topics."""

from __future__ import annotations

import subprocess
import sys
import time

NODE = {"crank": "valvetrain_twin.ros.crank_publisher", "sim": "valvetrain_twin.ros.sim_node",
        "monitor": "valvetrain_twin.ros.monitor_node"}


def spawn(node: str, env: dict, params: dict | None = None, params_file=None,
          ros_args: list[str] | None = None) -> subprocess.Popen:
    """Start a node process; ``ros_args``: more ``--ros-args`` (e.g. ``["-r", "__ns:=/bench1"]``)."""
    from valvetrain_twin.demo import ros_value

    cmd = [sys.executable, "-m", NODE.get(node, node), "--ros-args", *(ros_args or [])]
    if params_file:
        cmd += ["--params-file", str(params_file)]
    for k, v in (params or {}).items():
        cmd += ["-p", f"{k}:={ros_value(v)}"]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def stop(*procs, sig_first: bool = True) -> None:
    """SIGINT, then kill: every child ends (called in finally)."""
    import signal

    for p in procs:
        if p is None or p.poll() is not None:
            continue
        if sig_first:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(5)
                continue
            except subprocess.TimeoutExpired:
                pass
        p.kill()
        p.wait(10)


def output(p: subprocess.Popen) -> str:
    try:
        return p.stdout.read() if p.stdout and p.poll() is not None else ""
    except ValueError:
        return ""


class Collector:
    """An in-process node on the test's domain that keeps what arrives on some topics."""

    def __init__(self, name: str = "collector"):
        import rclpy
        from rclpy.context import Context

        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.executor = _executor_for(self.ctx)
        self.executor.add_node(self.node)
        self.got: dict[str, list] = {}

    def sub(self, topic: str, msg_type, qos_key: str, keep=lambda m: m):
        from valvetrain_twin.ros.common import qos_profile

        lst = self.got.setdefault(topic, [])
        self.node.create_subscription(msg_type, topic, lambda m: lst.append((time.time(), keep(m))),
                                      qos_profile(qos_key))
        return lst

    def spin(self, seconds: float, until=None) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)
            if until is not None and until():
                return True
        return until is None

    def close(self):
        import rclpy

        try:
            self.executor.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: BLE001
            pass
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def _executor_for(ctx):
    try:
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=ctx)
    except Exception:  # noqa: BLE001
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor(context=ctx)
