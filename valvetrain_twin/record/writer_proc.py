"""A bag writer in a child process, fed through a pipe: recording beside the dynamics without a second
Python thread in their process (``twin_node --record``).

Why a process: a writer *thread* beside sim_node in one process takes the GIL from the message path.
Held to a quarter of a core (docs/benchmarks.md §7k) the thread alone, writing nothing, raised the p99
latency from 14 to 63 ms; the same writer as its own process kept it at 9-13 ms. Here the executor
thread only copies each message's CDR bytes into a pipe (``os.write``, non-blocking: a pipe that is full
keeps the rest in a bounded queue that the next message or :meth:`WriterProcess.pump` sends on), and
the child (:func:`child_main`, also ``python -m valvetrain_twin.record.writer_proc``) owns the :class:`~valvetrain_twin.record.bag.BagWriter`,
its chunk compression, file I/O and the optional live Rerun view.

Protocol on the child's stdin, frames of ``<B I Q I`` (kind, key length, t [ns], payload length), the
key (UTF-8) and the payload: kind 0 the writer's settings (pickle, first frame), 1 a topic declaration
(pickle: type, rosbags ``Qos`` list, contract topic name), 2 a message (the CDR bytes), 3 close (pickle:
``custom_data``). The child answers on stdout with one JSON line when it closed the bag (path, message
count, counts per topic) or failed (``error``, ``hint``). End of input without a close frame (the parent
died, even by SIGKILL) closes the bag as it stands: the recording survives its recorder.

Errors name the fault: a child that died or a bag it could not write raises
:class:`~valvetrain_twin.errors.BagError` in the parent at the next call.
"""

from __future__ import annotations

import collections
import fcntl
import json
import os
import pickle
import select
import struct
import subprocess
import sys
import time
from pathlib import Path

from ..errors import BagError, TwinError

FRAME = struct.Struct("<BIQI")
INIT, TOPIC, MESSAGE, CLOSE = 0, 1, 2, 3
#: the pipe's buffer asked for (Linux ``F_SETPIPE_SZ``; /proc/sys/fs/pipe-max-size, 1 MiB by default,
#: bounds it): about 3 of the demo's blocks at 0.1°, so that the child's scheduling never blocks a write
PIPE_BYTES = 1 << 20
_F_SETPIPE_SZ = 1031


class WriterProcess:
    """The parent's end: :meth:`add_topic` / :meth:`write` like a BagWriter, :meth:`close` returns the path.

    ``max_pending``: bytes kept while the pipe is full; a message beyond it is refused (:meth:`write`
    returns False, the caller counts it as dropped). ``rerun``: keyword arguments of
    :class:`~valvetrain_twin.record.rerun_log.TwinRerun` for a live view in the child (None: none)."""

    def __init__(self, path, *, storage: str = "mcap", compression: str = "none", split_size: int = 0,
                 split_duration: float = 0.0, flush_period: float = 0.5, custom_data: dict | None = None,
                 rerun: dict | None = None, max_pending: int = 512_000_000, python: str = sys.executable):
        self.path = Path(path)
        self.max_pending = int(max_pending)
        self.closed = False
        self.message_count = 0            # as the child reported at close (sent: messages_sent)
        self.messages_sent = 0
        self.topic_counts: dict[str, int] = {}
        self.rerun_url: str | None = None
        self._pending: collections.deque = collections.deque()
        self._pending_bytes = 0
        self.pending_peak_bytes = 0
        self._error: BagError | None = None
        env = dict(os.environ)
        env.setdefault("OPENBLAS_NUM_THREADS", "1")
        # the child imports this very package, wherever it was found (a colcon install, a source tree):
        # its folder appended to the child's path (appended: it never shadows the standard library)
        root = str(Path(__file__).resolve().parents[2])
        boot = (f"import sys; sys.path.append({root!r}); "
                "from valvetrain_twin.record.writer_proc import child_main; sys.exit(child_main())")
        self.proc = subprocess.Popen([python, "-c", boot], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, env=env, close_fds=True)
        self._fd = self.proc.stdin.fileno()
        try:
            fcntl.fcntl(self._fd, _F_SETPIPE_SZ, PIPE_BYTES)
        except OSError:
            pass                          # a smaller pipe only means more waits in the queue
        settings = dict(path=str(self.path), storage=storage, compression=compression, split_size=int(split_size),
                        split_duration=float(split_duration), flush_period=float(flush_period),
                        custom_data=dict(custom_data or {}), rerun=rerun)
        self._send_blocking(_frame(INIT, "", 0, pickle.dumps(settings)))
        hello = self._read_reply(timeout=60.0)        # the child opened the bag (or says why not)
        if "error" in hello:
            self._error = BagError(hello["error"], hello.get("hint", ""))
            self._reap()
            raise self._error
        self.rerun_url = hello.get("rerun_url")
        os.set_blocking(self._fd, False)

    # ------------------------------------------------------------------------------ parent side
    def add_topic(self, key: str, msgtype: str, qos, name: str = "") -> None:
        self._queue(_frame(TOPIC, key, 0, pickle.dumps((msgtype, list(qos), name))))

    def write(self, key: str, t_ns: int, data) -> bool:
        """Queue one message (its CDR bytes) and send what the pipe takes; False: refused (queue full)."""
        n = len(data)
        if self._pending_bytes + n > self.max_pending:
            self.pump()
            if self._pending_bytes + n > self.max_pending:
                return False
        k = key.encode()
        self._queue(FRAME.pack(MESSAGE, len(k), int(t_ns), n) + k)
        self._queue(data if isinstance(data, (bytes, memoryview)) else bytes(data))
        self.messages_sent += 1
        return True

    @property
    def pending_bytes(self) -> int:
        return self._pending_bytes

    def check(self) -> None:
        """Raise the child's fault (its BagError, or its death) once it is known."""
        if self._error is not None:
            raise self._error
        if self.proc.poll() is not None and not self.closed:
            reply = self._read_reply(timeout=0.5)
            self._error = BagError(reply.get("error") or f"the bag writer process exited with code {self.proc.returncode}",
                                   reply.get("hint") or f"the bag {self.path} keeps what reached it; see the log above")
            raise self._error

    def pump(self) -> None:
        """Send queued bytes while the pipe takes them (never blocks)."""
        q = self._pending
        while q:
            buf = q[0]
            try:
                n = os.write(self._fd, buf)
            except BlockingIOError:
                return
            except (BrokenPipeError, OSError):
                self._pending.clear()
                self._pending_bytes = 0
                self.check()
                raise BagError("the bag writer process closed its input", f"the bag {self.path} keeps what reached it") from None
            self._pending_bytes -= n
            if n == len(buf):
                q.popleft()
            else:
                q[0] = memoryview(buf)[n:]
                return

    def close(self, custom_data: dict | None = None, timeout: float = 120.0) -> Path:
        """Send the rest and the close frame, wait for the child to close the bag; returns its path."""
        if self.closed:
            return self.path
        self.check()
        self._queue(_frame(CLOSE, "", 0, pickle.dumps({str(k): str(v) for k, v in (custom_data or {}).items()})))
        os.set_blocking(self._fd, True)
        try:
            while self._pending:
                buf = self._pending.popleft()
                self._pending_bytes -= len(buf)
                self._send_blocking(buf)
            self.proc.stdin.close()
        except (BrokenPipeError, OSError):
            pass
        reply = self._read_reply(timeout=timeout)
        self._reap(timeout)
        self.closed = True
        if "error" in reply:
            self._error = BagError(reply["error"], reply.get("hint", ""))
            raise self._error
        if not reply:
            self._error = BagError(f"the bag writer process ended without closing {self.path} "
                                   f"(exit code {self.proc.returncode})", "the bag keeps what reached the file")
            raise self._error
        self.message_count = int(reply.get("message_count", 0))
        self.topic_counts = dict(reply.get("topic_counts", {}))
        return self.path

    def kill(self) -> None:
        """End the child at once (its bag is closed as it stands when its input ends)."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        self._reap(10.0)
        self.closed = True

    # ------------------------------------------------------------------------------ internals
    def _queue(self, buf) -> None:
        self._pending.append(buf)
        self._pending_bytes += len(buf)
        if self._pending_bytes > self.pending_peak_bytes:
            self.pending_peak_bytes = self._pending_bytes
        self.pump()

    def _send_blocking(self, buf) -> None:
        mv = memoryview(buf)
        while mv:
            try:
                n = os.write(self._fd, mv)
            except BlockingIOError:
                select.select([], [self._fd], [], 1.0)
                continue
            mv = mv[n:]

    def _read_reply(self, timeout: float) -> dict:
        out = self.proc.stdout
        if out is None:
            return {}
        r, _, _ = select.select([out], [], [], timeout)
        if not r:
            return {}
        line = out.readline()
        try:
            return json.loads(line) if line.strip() else {}
        except ValueError:
            return {"error": f"the bag writer process answered {line[:200]!r}"}

    def _reap(self, timeout: float = 10.0) -> None:
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def _frame(kind: int, key: str, t_ns: int, payload: bytes) -> bytes:
    k = key.encode()
    return FRAME.pack(kind, len(k), t_ns, len(payload)) + k + payload


# ================================================================================== child side

class _Input:
    """Frames from a file descriptor; ``idle`` is called when nothing came for ``idle_s``."""

    def __init__(self, fd: int, idle, idle_s: float):
        self.fd, self.idle, self.idle_s = fd, idle, idle_s
        self.buf = bytearray()
        self.eof = False

    def _fill(self, need: int) -> bool:
        while len(self.buf) < need:
            r, _, _ = select.select([self.fd], [], [], self.idle_s)
            if not r:
                self.idle()
                continue
            chunk = os.read(self.fd, max(PIPE_BYTES, need - len(self.buf)))
            if not chunk:
                self.eof = True
                return False
            self.buf += chunk
        return True

    def frame(self):
        if not self._fill(FRAME.size):
            return None
        kind, nk, t_ns, n = FRAME.unpack_from(self.buf, 0)
        if not self._fill(FRAME.size + nk + n):
            return None
        k0 = FRAME.size
        key = bytes(self.buf[k0:k0 + nk]).decode()
        payload = bytes(self.buf[k0 + nk:k0 + nk + n])
        del self.buf[:k0 + nk + n]
        return kind, key, t_ns, payload


_REPLIES = None          # the child's answers: its original stdout (sys.stdout goes to stderr)


def _reply(obj: dict) -> None:
    _REPLIES.write(json.dumps(obj) + "\n")
    _REPLIES.flush()


def child_main() -> int:
    """The child: open the bag, write what comes, close it at the close frame or at the end of input."""
    global _REPLIES
    import signal

    from .bag import BagWriter

    # a Ctrl-C in the terminal (or a launcher's signal to the process group) reaches this child too: the
    # parent decides; the child ends when its input does (the parent's close, or the parent's death)
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)

    _REPLIES = os.fdopen(os.dup(sys.stdout.fileno()), "w")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())       # a library's print never breaks the replies
    inp = _Input(sys.stdin.fileno(), lambda: None, 3600.0)
    first = inp.frame()
    if first is None or first[0] != INIT:
        return 2
    s = pickle.loads(first[3])
    rerun = None
    try:
        w = BagWriter(s["path"], storage=s["storage"], compression=s["compression"], split_size=s["split_size"],
                      split_duration=s["split_duration"], flush_period=s["flush_period"], custom_data=s["custom_data"])
        w.open()
        if s.get("rerun"):
            from .rerun_log import TwinRerun

            rerun = TwinRerun(**s["rerun"])
    except TwinError as exc:
        _reply({"error": exc.message, "hint": exc.hint or ""})
        return 1
    _reply({"opened": str(w.path), "rerun_url": getattr(rerun, "url", None) if rerun is not None else None})
    inp.idle, inp.idle_s = w.maybe_flush, max(0.01, s["flush_period"] / 2)
    names: dict[str, tuple[str, str]] = {}     # key -> (contract name, type), for the Rerun view
    custom = None
    last_flush = time.monotonic()
    try:
        while True:
            f = inp.frame()
            if f is None:
                break
            kind, key, t_ns, payload = f
            if kind == MESSAGE:
                w.write(key, t_ns, payload)
                if rerun is not None and key in names:
                    log_rerun(rerun, names[key][0], names[key][1], payload)
            elif kind == TOPIC:
                msgtype, qos, name = pickle.loads(payload)
                w.add_topic(key, msgtype, qos)
                names[key] = (name, msgtype)
            elif kind == CLOSE:
                custom = pickle.loads(payload)
                break
            now = time.monotonic()
            if now - last_flush >= s["flush_period"]:   # a busy stream never idles: flush on time anyway
                w.maybe_flush()
                last_flush = now
        if rerun is not None:
            try:
                rerun.close()
            except Exception:  # noqa: BLE001 - the view never costs the recording
                pass
        w.close(custom_data=custom)
    except TwinError as exc:
        _reply({"error": exc.message, "hint": exc.hint or ""})
        return 1
    _reply({"closed": str(w.path), "message_count": w.message_count, "topic_counts": w.topic_counts,
            "input_ended": custom is None})
    return 0


def log_rerun(rerun, name: str, msgtype: str, data: bytes) -> None:
    """Live Rerun view of a recorded message: a sample block or an event, decoded from its CDR bytes."""
    from .bag import typestore

    if name not in ("valvetrain/samples", "valvetrain/events"):
        return
    try:
        msg = typestore().deserialize_cdr(data, msgtype)
        if name == "valvetrain/samples":
            from ..contract import parse_channel_label

            cols = [n for n, _ in parse_channel_label(msg.layout.dim[1].label)]
            rerun.log_block(msg.data.reshape(-1, len(cols)), cols)
        else:
            rerun.log_events([json.loads(msg.data)])
    except Exception as exc:  # noqa: BLE001 - the view never stops the recording
        print(f"[recorder] Rerun logging of {name} failed: {exc}", file=sys.stderr, flush=True)


if __name__ == "__main__":
    sys.exit(child_main())
