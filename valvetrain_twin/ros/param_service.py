"""Parameter services whose slow check runs off the executor (issue 11 §7).

rclpy's parameter services call a node's ``on_set_parameters`` callbacks on the executor thread: a
check that loads a valvetrain (sim_node's ``config_file`` or ``set``: ~0.2 s for the shipped
YAML, 4-5 s for a 1 MiB one on a busy 2-core machine) holds every subscription and timer of the
node that long, so the crank input stops being processed.

:class:`OffExecutorParameterService` serves a node's ``set_parameters`` and
``set_parameters_atomically`` from a helper node (``<node>_param_service``, same context, no
parameters of its own) spun by its own executor in a thread; the four read-only services stay
rclpy's own, on the node. For each call the helper thread

1. checks the descriptors as rclpy would (type, range, read-only) and refuses at once with rclpy's
   reason;
2. runs the node's ``prepare(params)`` in a worker thread and waits for it at most ``timeout_s``
   (the node's executor keeps running every callback meanwhile);
3. hands the prepared result to the node's executor (a tick of its loop, poked awake; a 10 ms timer elsewhere): there, when the node's
   ``param_generation`` did not change during the check (else the check runs again),
   ``node.take_prepared(params, result)`` and ``node.set_parameters_atomically(params)`` swap it in;
4. sends the reply as soon as that returned.

**What the reply means**: as before, it is sent when the change has been checked and applied
(``successful = true``) or refused (the reason); only the node's executor is not held meanwhile.
``successful = false`` also comes as ``validation took longer than T s`` (the change is not
applied, whatever the late check finds). A change made in process (``node.set_parameters``) still
runs the check synchronously. (An ``async`` service callback on the node's own EventsExecutor was
tried first: the executor resumed it only behind its backlog of crank messages, so on a busy
machine the reply came seconds after the change had been applied.)
"""

from __future__ import annotations

import atexit
import sys
import threading
import time
import weakref
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from typing import Any, Callable

from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import (DescribeParameters, GetParameters, GetParameterTypes, ListParameters, SetParameters,
                                SetParametersAtomically)
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.parameter import Parameter
from rclpy.parameter_service import ParameterService
from rclpy.qos import qos_profile_parameters

from ..errors import TwinError
from .ticks import create_tick, soft_ticks_on

__all__ = ["OffExecutorParameterService", "ReadOnlyParameterService", "destroy_all"]

#: the services whose helper thread may still run (:func:`destroy_all` stops them)
_LIVE: weakref.WeakSet = weakref.WeakSet()


def destroy_all() -> None:
    """Stop every parameter service still running. A node that was never shut down (a later node of the
    same process refused its configuration: ``twin_node`` with ``camshaft_mode`` and no camshaft) left its
    helper thread waiting in rclpy's C++ at the interpreter's exit, which then aborted (``terminate called
    without an active exception``, exit code 134) after the clear error. The interpreter's exit calls this
    (atexit: before the C++ objects go); a node's own shutdown stops its service as before."""
    for svc in list(_LIVE):
        try:
            svc.destroy()
        except Exception:  # noqa: BLE001 - best effort at exit
            pass


atexit.register(destroy_all)

#: the interpreter's GIL switch interval while a check runs in the worker [s] (default 0.005)
SWITCH_INTERVAL_S = 0.0005
#: period of the node's timer that takes a checked change on its executor [s] (an rclpy timer)
APPLY_TICK_S = 0.01
#: the same as a tick of the node's loop (``ros/ticks.py``), poked awake when a change is ready [s]
APPLY_POKED_TICK_S = 0.5


def _refused(reason: str) -> SetParametersResult:
    return SetParametersResult(successful=False, reason=reason)


class ReadOnlyParameterService(ParameterService):
    """rclpy's describe / get / get_types / list parameter services of ``node`` (not the set ones)."""

    def __init__(self, node):  # noqa: D107 - rclpy's ParameterService.__init__ would create all six
        import weakref

        self._node_weak_ref = weakref.ref(node)
        fq = node.get_fully_qualified_name()
        for srv, name, cb in ((DescribeParameters, "describe_parameters", self._describe_parameters_callback),
                              (GetParameters, "get_parameters", self._get_parameters_callback),
                              (GetParameterTypes, "get_parameter_types", self._get_parameter_types_callback),
                              (ListParameters, "list_parameters", self._list_parameters_callback)):
            node.create_service(srv, f"{fq}/{name}", cb, qos_profile=qos_profile_parameters)


class OffExecutorParameterService:
    """The set services of ``node`` on a helper thread (see module docstring).

    ``prepare(params) -> Any``: runs in the worker thread, raises TwinError (or any exception) to
    refuse; it must not change the node. ``needs_prepare(params) -> bool``: False = no check off the
    executor (cheap parameters). The node provides ``param_generation`` (int, incremented whenever a
    change is applied) and ``take_prepared(params, result)`` (``result`` None: clear it). Create the
    node with ``start_parameter_services=False``; this creates the read-only services too.
    """

    def __init__(self, node, prepare: Callable[[list], Any], needs_prepare: Callable[[list], bool],
                 timeout_s: float = 30.0):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self._node = node
        self._prepare = prepare
        self._needs = needs_prepare
        self.timeout_s = float(timeout_s)
        self._read_only = ReadOnlyParameterService(node)
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"{node.get_name()}-param-check")
        #: (wall seconds of the check, successful) of the last 100 checks run in the worker (diagnostics)
        self.checks: deque = deque(maxlen=100)
        self._jobs: deque = deque()
        # the node's executor takes the checked changes at its next tick (the EventsExecutor of rclpy 9 has
        # no guard conditions): a tick of the node's loop, poked when a change is ready, or a 10 ms timer
        self._tick = create_tick(node, APPLY_POKED_TICK_S if soft_ticks_on() else APPLY_TICK_S, self._on_executor)
        fq = node.get_fully_qualified_name()
        self._helper = rclpy.create_node(f"{node.get_name()}_param_service", namespace=node.get_namespace(),
                                         context=node.context, start_parameter_services=False,
                                         enable_rosout=False)
        self._helper.create_service(SetParameters, f"{fq}/set_parameters", self._set_parameters_callback,
                                    qos_profile=qos_profile_parameters)
        self._helper.create_service(SetParametersAtomically, f"{fq}/set_parameters_atomically",
                                    self._set_parameters_atomically_callback, qos_profile=qos_profile_parameters)
        self._executor = SingleThreadedExecutor(context=node.context)
        self._executor.add_node(self._helper)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name=f"{node.get_name()}-param-service", daemon=True)
        self._thread.start()
        _LIVE.add(self)

    # ---------------------------------------------------------------- helper thread
    def _spin(self) -> None:
        while not self._stop.is_set() and self._node.context.ok():
            try:
                self._executor.spin_once(timeout_sec=0.5)   # a request wakes it; the timeout: how soon it sees a stop
            except Exception:  # noqa: BLE001 - context shut down / executor gone: the node is stopping
                if self._stop.is_set() or not self._node.context.ok():
                    return
                time.sleep(0.1)

    def _set_parameters_callback(self, request, response):
        for p in request.parameters:
            response.results.append(self.set_atomically([Parameter.from_parameter_msg(p)]))
        return response

    def _set_parameters_atomically_callback(self, request, response):
        response.result = self.set_atomically([Parameter.from_parameter_msg(p) for p in request.parameters])
        return response

    def set_atomically(self, params: list) -> SetParametersResult:
        """Check ``params`` in the worker, then set them atomically on the node's executor (helper thread)."""
        node = self._node
        try:
            if any(not node.has_parameter(p.name) for p in params) or not self._needs(params):
                return self._on_node(params, None, None)
            pre = node._apply_descriptors(params, node._descriptors, True)   # rclpy's own first check
        except ParameterNotDeclaredException as exc:
            return _refused(str(exc))
        except AttributeError:      # another rclpy: its set_parameters_atomically checks them at the end
            pre = SetParametersResult(successful=True)
        if not pre.successful:
            return pre
        for _ in range(5):
            gen = node.param_generation
            ok, value = self._check(params)
            if not ok:
                return _refused(value)
            res = self._on_node(params, value, gen)
            if res is not None:
                return res
        return _refused("other parameter changes were applied while this one was checked (5 times): try again")

    def _check(self, params: list) -> tuple[bool, Any]:
        """(True, prepare's result) or (False, reason): the check in the worker, at most ``timeout_s``."""
        def run():
            t0 = time.monotonic()
            # while the check runs, the executor thread waits for the GIL at each callback: at the default
            # 5 ms switch interval a thread woken every 1 ms ran 113 times a second while a 1 MiB YAML was
            # parsed beside it, at 0.5 ms 361 times (docs/reliability.md). (A lower OS priority for this
            # thread made it worse: preempted while it holds the GIL, it holds up the executor.)
            interval = sys.getswitchinterval()
            sys.setswitchinterval(min(interval, SWITCH_INTERVAL_S))
            try:
                out = (True, self._prepare(params))
            except TwinError as exc:
                out = (False, str(exc))
            except Exception as exc:  # noqa: BLE001 - a refused change must never kill the node
                out = (False, f"{type(exc).__name__}: {exc}")
            finally:
                sys.setswitchinterval(interval)
            self.checks.append((time.monotonic() - t0, out[0]))
            return out

        fut = self._pool.submit(run)
        try:
            return fut.result(timeout=self.timeout_s)
        except FutureTimeout:
            return False, (f"validation took longer than {self.timeout_s:g} s: the change is not applied "
                           "(give a smaller config)")

    def _on_node(self, params: list, value: Any, gen: int | None) -> SetParametersResult | None:
        """Run the set on the node's executor and wait for its result (None: the generation changed)."""
        job = {"params": params, "value": value, "gen": gen, "done": threading.Event(), "result": None}
        self._jobs.append(job)
        self._tick.poke()
        if not job["done"].wait(self.timeout_s + 30.0):
            return _refused("the node did not take the change (its executor is not running)")
        return job["result"]

    # ---------------------------------------------------------------- node's executor
    def _on_executor(self) -> None:
        node = self._node
        while self._jobs:
            job = self._jobs.popleft()
            try:
                if job["gen"] is not None and node.param_generation != job["gen"]:
                    job["result"] = None            # another change was applied meanwhile: check again
                    continue
                node.take_prepared(job["params"], job["value"])
                try:
                    job["result"] = node.set_parameters_atomically(job["params"])
                finally:
                    node.take_prepared(job["params"], None)
            except ParameterNotDeclaredException as exc:
                job["result"] = _refused(str(exc))
            except Exception as exc:  # noqa: BLE001 - reported to the caller, never kills the node
                job["result"] = _refused(f"{type(exc).__name__}: {exc}")
            finally:
                job["done"].set()

    def destroy(self) -> None:
        """Stop the helper thread and the worker (a check in progress finishes; its result is dropped)."""
        _LIVE.discard(self)
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(2.0)
        try:
            self._executor.shutdown(timeout_sec=1.0)
            self._helper.destroy_node()
        except Exception:  # noqa: BLE001 - best effort at exit
            pass
        self._pool.shutdown(wait=False, cancel_futures=True)
