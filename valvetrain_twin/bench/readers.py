"""Readers of bench measurement files: ASAM MDF4 (``asammdf``), NI TDMS (``npTDMS``), CSV (``csv`` + numpy).

Each opens the file once (:func:`open_bench_file`) and hands out channels as :class:`Series`:
the file's physical values (MDF4 conversions applied by asammdf), their time [s] from the file's
start, and the unit the file states. A channel the file does not have is a
:class:`~valvetrain_twin.errors.BenchDataError` naming it (with the closest names the file has);
a file that cannot be read at all (truncated MDF4, not a TDMS file, empty CSV) is one naming the file.
"""

from __future__ import annotations

import csv
import difflib
import gc
import importlib
import io
import logging
import math
import re
import struct
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import BenchDataError


@dataclass
class Series:
    """One channel of a file: ``t`` [s since the file's start], ``v`` (physical values), ``unit`` as the file says."""
    name: str
    t: np.ndarray
    v: np.ndarray
    unit: str | None = None


def _close(names, name):
    m = difflib.get_close_matches(name, list(names), n=3, cutoff=0.5)
    return f" (did you mean {', '.join(repr(x) for x in m)}?)" if m else ""


def _missing(file, name, names, what="channel") -> BenchDataError:
    names = list(names)
    return BenchDataError(f"{file}: no {what} {name!r}{_close(names, name)}",
                          f"the file has {len(names)} channels: {', '.join(names[:8])}{', ...' if len(names) > 8 else ''}",
                          channel=name)


class BenchFile:
    """Base: ``start_time_s`` (epoch seconds of the file's start, None when the file does not say),
    ``names`` (channel names), :meth:`get`, ``warnings`` (what the reader noticed)."""

    format = ""

    def __init__(self, path):
        self.path = Path(path)
        self.start_time_s: float | None = None
        self.warnings: list[str] = []

    @property
    def names(self) -> list[str]:  # pragma: no cover - overridden
        return []

    def get(self, name: str, group: int | None = None, time_channel: str | None = None,
            time_factor: float = 1.0) -> Series:  # pragma: no cover - overridden
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _need(module: str, name: str, dist: str | None = None):
    """``module.name``, or a BenchDataError saying how to install the library (a ROS-distro install
    that skipped the pip line of the README)."""
    try:
        return getattr(importlib.import_module(module), name)
    except ImportError:
        raise BenchDataError(f"the {dist or module} library is not installed: it reads this file format",
                             f"pip install -c constraints.txt {dist or module}") from None


# ------------------------------------------------------------------------------------ MDF4
def _check_mdf_links(path: Path) -> None:
    """The identification block and the header block's links must lie inside the file: a file cut
    short (a DAQ killed while writing, a copy broken off) fails here with one line instead of
    asammdf's ``seek out of range`` deep in its parser. Layout: ASAM MDF 4.1 §4.3 (ID block, 64
    bytes) and §4.4 (HD block at 64: ``##HD``, reserved, length u64, link count u64, links u64 ...)."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(64 + 24 + 8 * 6)
    if len(head) < 64 or not head.startswith(b"MDF "):
        raise BenchDataError(f"{path}: not an MDF file (no 'MDF' identification block)",
                             "give an ASAM MDF4 file (.mf4) or set format in the mapping", channel=None)
    ver = head[8:16].decode("ascii", "replace").strip()
    if not ver.startswith("4"):
        return  # MDF3: asammdf reads it; its layout differs (no check here)
    if len(head) < 64 + 24 or head[64:68] != b"##HD":
        raise BenchDataError(f"{path}: MDF {ver} file truncated or damaged: no header block at byte 64 "
                             f"(file has {size} bytes)", "re-export the measurement or copy it again")
    n_links = struct.unpack_from("<Q", head, 64 + 16)[0]
    links = struct.unpack_from(f"<{min(n_links, 6)}Q", head, 64 + 24)
    beyond = [x for x in links if x >= size]
    if beyond:
        raise BenchDataError(f"{path}: MDF {ver} file truncated: its header points to byte {max(beyond):,} but the "
                             f"file ends at {size:,} bytes", "the recording was cut short (DAQ stopped while "
                             "writing, or an incomplete copy): re-export or copy it again")


class _MdfFile(BenchFile):
    format = "mdf4"

    def __init__(self, path):
        super().__init__(path)
        MDF = _need("asammdf", "MDF")

        _check_mdf_links(self.path)
        hook = sys.unraisablehook
        sys.unraisablehook = lambda *_a: None    # asammdf's __del__ of a half-built object on a bad file
        try:
            self.mdf = MDF(str(self.path))
        except Exception as exc:  # noqa: BLE001 - asammdf raises anything on a damaged file
            raise BenchDataError(f"{self.path}: MDF file unreadable, truncated or damaged "
                                 f"({type(exc).__name__}: {str(exc)[:120]})", "re-export the measurement") from None
        finally:
            gc.collect()
            sys.unraisablehook = hook
        try:
            st = self.mdf.header.start_time
            self.start_time_s = float(st.timestamp())
        except Exception:  # noqa: BLE001
            self.start_time_s = None

    @property
    def names(self):
        return [n for n in self.mdf.channels_db if n and not n.startswith("$")]

    def get(self, name, group=None, time_channel=None, time_factor=1.0):
        db = self.mdf.channels_db
        if name not in db:
            raise _missing(self.path, name, self.names)
        occ = db[name]
        if group is None and len(occ) > 1:
            raise BenchDataError(f"{self.path}: channel {name!r} is in {len(occ)} groups "
                                 f"({', '.join(str(g) for g, _ in occ)})", "add 'group: N' to its mapping",
                                 channel=name)
        try:
            s = self.mdf.get(name, group=group) if group is not None else self.mdf.get(name)
        except Exception as exc:  # noqa: BLE001
            raise BenchDataError(f"{self.path}: channel {name!r} unreadable ({type(exc).__name__}: {str(exc)[:100]})",
                                 channel=name) from None
        v = np.asarray(s.samples)
        if v.dtype.kind not in "fiub":
            raise BenchDataError(f"{self.path}: channel {name!r} holds {v.dtype} values, not numbers", channel=name)
        return Series(name, np.asarray(s.timestamps, dtype=np.float64), v.astype(np.float64), s.unit or None)

    def close(self):
        try:
            self.mdf.close()
        except Exception:  # noqa: BLE001
            pass


# ------------------------------------------------------------------------------------ TDMS
class _NptdmsLog(logging.Handler):
    def __init__(self, sink):
        super().__init__(logging.WARNING)
        self.sink = sink

    def emit(self, record):
        self.sink.append(f"TDMS: {record.getMessage()}")


class _TdmsFile(BenchFile):
    format = "tdms"

    def __init__(self, path):
        super().__init__(path)
        TdmsFile = _need("nptdms", "TdmsFile", "npTDMS")

        log = logging.getLogger("nptdms")
        h = _NptdmsLog(self.warnings)
        old = log.propagate
        log.addHandler(h)
        log.propagate = False
        try:
            self.tdms = TdmsFile.read(str(self.path))
        except Exception as exc:  # noqa: BLE001 - npTDMS raises ValueError/KeyError/struct.error on bad files
            raise BenchDataError(f"{self.path}: TDMS file unreadable or damaged ({type(exc).__name__}: "
                                 f"{str(exc)[:120]})", "give a TDMS file written by LabVIEW / npTDMS") from None
        finally:
            log.removeHandler(h)
            log.propagate = old
        self._chans = {f"{g.name}/{c.name}": c for g in self.tdms.groups() for c in g.channels()}
        for c in self._chans.values():
            st = c.properties.get("wf_start_time")
            if st is not None:
                self.start_time_s = _epoch(st)
                break

    @property
    def names(self):
        return list(self._chans)

    def _channel(self, name):
        c = self._chans.get(name)
        if c is None:
            # a bare channel name that is unique over the groups
            hits = [k for k in self._chans if k.split("/", 1)[1] == name]
            if len(hits) == 1:
                return self._chans[hits[0]]
            raise _missing(self.path, name, self.names)
        return c

    def get(self, name, group=None, time_channel=None, time_factor=1.0):
        c = self._channel(name)
        v = np.asarray(c[:])
        if v.dtype.kind not in "fiub":
            raise BenchDataError(f"{self.path}: channel {name!r} holds {v.dtype} values, not numbers", channel=name)
        if time_channel:
            tc = self._channel(time_channel)
            t = np.asarray(tc[:], dtype=np.float64) * time_factor
            n = min(t.size, v.size)
            if n < v.size:
                self.warnings.append(f"{name}: {v.size - n} values past the end of the time channel {time_channel!r} dropped")
            t, v = t[:n], v[:n]
        else:
            try:
                t = np.asarray(c.time_track(), dtype=np.float64)
            except (KeyError, ValueError) as exc:
                raise BenchDataError(f"{self.path}: channel {name!r} has no waveform timing (wf_increment) "
                                     f"({exc})", "name the time channel in the mapping's time.channel",
                                     channel=name) from None
            st = c.properties.get("wf_start_time")
            if st is not None and self.start_time_s is not None:
                t = t + (_epoch(st) - self.start_time_s)
        unit = c.properties.get("unit_string") or c.properties.get("NI_UnitDescription") or None
        return Series(name, t, v.astype(np.float64), unit)


def _epoch(st) -> float:
    """np.datetime64 / datetime -> seconds since the epoch (UTC)."""
    if isinstance(st, np.datetime64):
        return float((st - np.datetime64("1970-01-01T00:00:00")) / np.timedelta64(1, "ns")) * 1e-9
    try:
        return float(st.timestamp())
    except Exception:  # noqa: BLE001
        return math.nan


# ------------------------------------------------------------------------------------- CSV
_HEAD_UNIT = re.compile(r"^\s*(?P<name>.*?)\s*[\[(](?P<unit>[^\])]*)[\])]\s*$")


class _CsvFile(BenchFile):
    """A text table: comment lines (``#``) first, a header row of names (``name [unit]`` or
    ``name (unit)`` tells the unit), optionally a row of units, then numbers. The delimiter (``,``,
    ``;``, tab) is sniffed; with ``;`` or tab a decimal comma is accepted. A last line cut short
    (an export stopped mid-line) is dropped with a warning."""

    format = "csv"

    def __init__(self, path):
        super().__init__(path)
        try:
            text = self.path.read_text(encoding="utf-8-sig", errors="replace")
        except OSError as exc:
            raise BenchDataError(f"{self.path}: cannot read ({exc.strerror or exc})") from None
        lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
        if len(lines) < 2:
            raise BenchDataError(f"{self.path}: no data rows (a CSV needs a header row and at least one row of numbers)")
        head = lines[0]
        delim = max((",", ";", "\t"), key=head.count)
        rows = list(csv.reader(io.StringIO("\n".join(lines)), delimiter=delim))
        header = [h.strip() for h in rows[0]]
        names, units = [], []
        for h in header:
            m = _HEAD_UNIT.match(h)
            names.append(m.group("name") if m else h)
            units.append(m.group("unit").strip() if m else None)
        body = rows[1:]
        if body and _units_row(body[0], delim):
            units = [u.strip() or None for u in body[0]] + [None] * (len(names) - len(body[0]))
            body = body[1:]
        ncol = len(names)
        if body and len(body[-1]) < ncol:
            self.warnings.append(f"CSV: last line has {len(body[-1])} of {ncol} fields (cut short): dropped")
            body = body[:-1]
        bad: dict[int, list] = {}          # column -> [count, first data row (1-based), first cell]
        data = np.full((len(body), ncol), np.nan)
        for i, r in enumerate(body):
            for j in range(min(ncol, len(r))):
                cell = r[j].strip()
                if delim != "," and "," in cell and "." not in cell:
                    cell = cell.replace(",", ".")
                try:
                    data[i, j] = float(cell) if cell else np.nan
                except ValueError:
                    b = bad.setdefault(j, [0, i + 1, r[j].strip()])
                    b[0] += 1
        for j, (cnt, row, cell) in bad.items():
            self.warnings.append(f"CSV: column {names[j]!r}: {cnt} cell(s) not a number, read as NaN (first: "
                                 f"data row {row}, {cell[:40]!r})")
        self._names, self._units, self._data = names, units, data

    @property
    def names(self):
        return list(self._names)

    def _col(self, name):
        if name not in self._names:
            raise _missing(self.path, name, self._names, "column")
        return self._names.index(name)

    def get(self, name, group=None, time_channel=None, time_factor=1.0):
        if not time_channel:
            raise BenchDataError(f"{self.path}: a CSV needs the mapping's time.channel (its time column)",
                                 "add time: {channel: <column>, unit: s} to the mapping", channel=name)
        j = self._col(name)
        t = self._data[:, self._col(time_channel)] * time_factor
        return Series(name, t, self._data[:, j].copy(), self._units[j])

    def unit_of(self, name):
        return self._units[self._col(name)]


def _units_row(r, delim) -> bool:
    """A row of units under the header: more of its cells are text than numbers (``s, deg, mm, 1`` is
    units; a data row with one text cell in it stays a data row, its cell read as NaN and warned of)."""
    cells = [c.strip() for c in r if c.strip()]
    num = 0
    for c in cells:
        try:
            float(c.replace(",", ".") if delim != "," else c)
            num += 1
        except ValueError:
            pass
    return len(cells) - num > num


READERS = {"mdf4": _MdfFile, "tdms": _TdmsFile, "csv": _CsvFile}


def open_bench_file(path, fmt: str) -> BenchFile:
    """Open ``path`` as ``fmt`` (mdf4, tdms, csv); BenchDataError when it is missing or unreadable."""
    p = Path(path)
    if not p.is_file():
        raise BenchDataError(f"bench file {str(p)!r} does not exist" if not p.exists() else f"{str(p)!r} is not a file",
                             "check the path")
    if p.stat().st_size == 0:
        raise BenchDataError(f"{p}: the file is empty (0 bytes)", "the recording was not written: re-export it")
    return READERS[fmt](p)
