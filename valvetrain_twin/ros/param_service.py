"""Parameter services whose slow check runs off the executor (issue 11 §7).

rclpy's parameter services call a node's ``on_set_parameters`` callbacks on the executor thread: a
check that loads a valvetrain (sim_node's ``config_file`` or ``set``: ~0.2 s for the shipped
YAML, 4-5 s for a 1 MiB one on a busy 2-core machine) holds every subscription and timer of the
node that long, so the crank input stops being processed.

:class:`OffExecutorParameterService` replaces the ``set_parameters`` and
``set_parameters_atomically`` services of a node (the four read-only services are rclpy's own).
For each call it

1. checks the descriptors on the executor (type, range, read-only: microseconds), exactly as
   rclpy would, and refuses at once with rclpy's reason;
2. runs the node's ``prepare(params)`` in a worker thread (one at a time, at most
   ``max_pending`` calls waiting), awaited by the service's coroutine: the executor keeps running
   every other callback meanwhile;
3. back on the executor, when the node's ``param_generation`` did not change during the check (no
   other change was applied meanwhile; else the check runs again), hands the prepared result to
   the node (``node.take_prepared(params, result)``) and calls ``node.set_parameters_atomically``,
   whose callbacks then only swap the result in.

**What the reply means**: it is sent when the change has been checked and applied (or refused),
as before; only the executor is not held while the caller waits. ``successful = false`` carries
the check's reason, or ``validation took longer than T s`` when ``prepare`` did not finish within
``timeout_s`` (the change is then not applied, whatever the late check finds), or ``busy`` when
``max_pending`` calls already wait. A change made in process (``node.set_parameters``) still runs
the check synchronously.

Needs the EventsExecutor (:func:`.common.events_executor_available`): rclpy's SingleThreadedExecutor
re-runs a pending coroutine at every turn, starving the node's timers while it waits; without the
EventsExecutor, sim_node keeps rclpy's synchronous services.
"""

from __future__ import annotations

import sys
import threading
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable

from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.parameter import Parameter
from rclpy.parameter_service import ParameterService
from rclpy.task import Future

from ..errors import TwinError

__all__ = ["OffExecutorParameterService"]

#: the interpreter's GIL switch interval while a check runs in the worker [s] (default 0.005)
SWITCH_INTERVAL_S = 0.0005


def _refused(reason: str) -> SetParametersResult:
    return SetParametersResult(successful=False, reason=reason)


class OffExecutorParameterService(ParameterService):
    """rclpy's ParameterService with the two set services asynchronous (see module docstring).

    ``prepare(params) -> Any``: runs in the worker thread, raises TwinError (or any exception) to
    refuse; it must not change the node. ``needs_prepare(params) -> bool``: False = the call goes
    straight to ``set_parameters_atomically`` on the executor (cheap parameters). The node provides
    ``param_generation`` (int, incremented whenever a change is applied) and
    ``take_prepared(params, result)`` (``result`` None: clear it).
    Create the node with ``start_parameter_services=False`` and this service in its ``__init__``.
    """

    def __init__(self, node, prepare: Callable[[list], Any], needs_prepare: Callable[[list], bool],
                 timeout_s: float = 30.0, max_pending: int = 4):
        self._prepare = prepare
        self._needs = needs_prepare
        self.timeout_s = float(timeout_s)
        self.max_pending = int(max_pending)
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"{node.get_name()}-param-check")
        self._pending = 0
        self._lock = threading.Lock()
        #: (wall seconds of the check, successful) of the last 100 checks run in the worker (diagnostics)
        self.checks: deque = deque(maxlen=100)
        super().__init__(node)

    # rclpy's ParameterService registers these two bound methods as the services' callbacks; a
    # coroutine callback is run as a task by the executor, which resumes it when the awaited
    # future is done and runs other callbacks in between
    async def _set_parameters_callback(self, request: SetParameters.Request,
                                       response: SetParameters.Response) -> SetParameters.Response:
        for p in request.parameters:
            response.results.append(await self.set_atomically([Parameter.from_parameter_msg(p)]))
        return response

    async def _set_parameters_atomically_callback(self, request: SetParametersAtomically.Request,
                                                  response: SetParametersAtomically.Response
                                                  ) -> SetParametersAtomically.Response:
        response.result = await self.set_atomically([Parameter.from_parameter_msg(p) for p in request.parameters])
        return response

    async def set_atomically(self, params: list) -> SetParametersResult:
        """Check ``params`` off the executor, then set them atomically on it (see module docstring)."""
        node = self._get_node()
        try:
            if any(not node.has_parameter(p.name) for p in params) or not self._needs(params):
                return node.set_parameters_atomically(params)
            pre = node._apply_descriptors(params, node._descriptors, True)   # rclpy's own first check
        except ParameterNotDeclaredException as exc:
            return _refused(str(exc))
        except AttributeError:      # another rclpy: its set_parameters_atomically checks them at the end
            pre = SetParametersResult(successful=True)
        if not pre.successful:
            return pre
        for _ in range(5):
            gen = node.param_generation
            ok, value = await self._in_worker(params)
            if not ok:
                return _refused(value)
            if node.param_generation != gen:
                continue            # another change was applied meanwhile: check against it again
            node.take_prepared(params, value)
            try:
                return node.set_parameters_atomically(params)
            except ParameterNotDeclaredException as exc:
                return _refused(str(exc))
            finally:
                node.take_prepared(params, None)
        return _refused("other parameter changes were applied while this one was checked (5 times): try again")

    async def _in_worker(self, params: list) -> tuple[bool, Any]:
        """(True, prepare's result) or (False, reason), awaited without holding the executor."""
        import time

        with self._lock:
            if self._pending >= self.max_pending:
                return False, (f"busy: {self._pending} parameter changes are being checked already "
                               "(try again when they are answered)")
            self._pending += 1
        fut = Future()
        done_lock = threading.Lock()

        def finish(value) -> None:
            with done_lock:
                if not fut.done():
                    fut.set_result(value)

        def run():
            t0 = time.monotonic()
            # while the check runs, the executor thread waits for the GIL at each callback: at the default
            # 5 ms switch interval a thread woken every 1 ms ran 113 times a second while a 1 MiB YAML was
            # parsed beside it, at 0.5 ms 361 times (docs/reliability.md). (A lower OS priority for this
            # thread would make it worse: preempted while it holds the GIL, it holds up the executor.)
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

        def ended(cf) -> None:
            with self._lock:
                self._pending -= 1
            finish(cf.result())

        self._pool.submit(run).add_done_callback(ended)
        timer = threading.Timer(self.timeout_s, finish, args=((False, f"validation took longer than "
                                                               f"{self.timeout_s:g} s: the change is not applied "
                                                               "(give a smaller config)"),))
        timer.daemon = True
        timer.start()
        try:
            return await fut
        finally:
            timer.cancel()

    def destroy(self) -> None:
        """Stop the worker (a check in progress finishes; its result is dropped)."""
        self._pool.shutdown(wait=False, cancel_futures=True)
