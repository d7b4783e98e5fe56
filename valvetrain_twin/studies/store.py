"""The study's results as an xarray Dataset in a Zarr store, written batch by batch.

Dims ``design`` x ``speed_rpm``; one coordinate per factor along ``design`` (its unit in attrs);
per-design responses and per-speed quantities with ``units`` and ``description`` attrs; ``valid``,
``reason`` (why a design is invalid), ``done`` (its batch is written) and ``is_base``. The study
(its YAML mapping as JSON), its fingerprint, the base config path and the batch size are in the
Dataset's attrs. The store is created whole (all NaN, ``done`` False) before the first batch runs
(its arrays' metadata and coordinates only, in one round trip of zarr's event loop: :func:`create_store`);
each finished batch is written into its own region (``design`` chunks = the batch size, so no two
batches share a chunk), so an interrupted study keeps every finished batch and ``--resume`` runs
the designs whose ``done`` is False: every design is in the store exactly once.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import warnings
from pathlib import Path

import numpy as np

from ..errors import InputError
from .evaluate import PER_SPEED, RESPONSES

FORMAT_VERSION = 1


def _coord_array(values: list):
    if any(isinstance(v, str) for v in values):
        return np.array([("" if v is None else str(v)) for v in values], dtype=object)
    return np.array([math.nan if v is None else float(v) for v in values], dtype=float)


def empty_dataset(st, designs: list[dict]):
    """The whole result Dataset before any design ran (NaN, done False)."""
    import xarray as xr

    n = len(designs)
    speeds = np.array(st.eval_speeds(), dtype=float)
    coords = {"design": np.arange(n), "speed_rpm": ("speed_rpm", speeds, {"units": "rpm",
                                                                            "long_name": "engine speed"})}
    for f in st.factors:
        coords[f.name] = ("design", _coord_array([d.get(f.name) for d in designs]),
                          {"units": f.unit, "config_path": f.path, "long_name": f.path})
    data = {}
    for k, (unit, better, desc) in RESPONSES.items():
        data[k] = ("design", np.full(n, np.nan), {"units": unit, "description": desc, "better": better})
    for k, (unit, desc) in PER_SPEED.items():
        data[k] = (("design", "speed_rpm"), np.full((n, len(speeds)), np.nan), {"units": unit, "description": desc})
    data["valid"] = ("design", np.zeros(n, dtype=bool), {"description": "the design loaded and ran"})
    data["reason"] = ("design", np.array([""] * n, dtype=object), {"description": "why the design is invalid"})
    data["done"] = ("design", np.zeros(n, dtype=bool), {"description": "the design's batch is in the store"})
    data["eval_s"] = ("design", np.full(n, np.nan), {"units": "s", "description": "wall time of the evaluation"})
    data["worker"] = ("design", np.array([""] * n, dtype=object), {"description": "Dask worker that ran the design"})
    base = np.zeros(n, dtype=bool)
    if st.include_base and n:
        base[0] = True
    data["is_base"] = ("design", base, {"description": "the base design (the config's own values)"})
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update({
        "title": f"valvetrain_twin study {st.name}",
        "study_name": st.name,
        "study": json.dumps(st.raw, sort_keys=True),
        "study_fingerprint": st.fingerprint(),
        "factors": json.dumps([f.name for f in st.factors]),
        "study_file": str(st.path) if st.path else "",
        "base_config": str(st.config_path),
        "valve": st.valve,
        "model": st.model,
        "design_type": st.design_type,
        "batch_size": st.batch_size or "auto",     # create_store puts the size it chunks by
        "rated_speed_rpm": st.rated_rpm if st.rated_rpm is not None else math.nan,
        "overspeed_rpm": st.overspeed_rpm if st.overspeed_rpm is not None else math.nan,
        "format_version": FORMAT_VERSION,
        "source": "valvetrain-twin explore",
    })
    return ds


def _to_zarr(ds, out, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zarr's notes on v3 string dtypes
        ds.to_zarr(str(out), consolidated=False, **kw)


def create_store(out: Path, ds, batch_size: int) -> None:
    """Write the empty Dataset to a new store; an existing path is refused."""
    out = Path(out)
    if out.exists():
        raise InputError(f"--out {str(out)!r} exists", "add --resume to continue that study, or remove it / choose "
                         "another path")
    ds.attrs["batch_size"] = int(batch_size)   # resume runs the same batches
    try:
        if not _create_direct(out, ds, batch_size):
            enc = {v: {"chunks": (batch_size,) + ds[v].shape[1:]} for v in ds.data_vars}
            _to_zarr(ds, out, mode="w-", encoding=enc)
    except OSError as exc:
        shutil.rmtree(out, ignore_errors=True)
        raise InputError(f"--out {str(out)!r}: cannot write the store ({exc.strerror or exc})",
                         "choose a writable path") from None


#: the float fill value xarray records in a zarr 3 array's attrs (``_FillValue``: NaN, little-endian, base64)
_NAN_FILL_B64 = "AAAAAAAA+H8="


def _create_direct(out: Path, ds, batch_size: int) -> bool:
    """Create the store of :func:`empty_dataset`'s ``ds`` with zarr 3's asynchronous API: every array's
    metadata concurrently, in one round trip of zarr's event loop, and only the chunks that are not
    the fill value (the coordinates, ``is_base``); False (nothing written) when zarr 3 is not there.

    The result is the store ``ds.to_zarr(mode="w-", encoding=chunks)`` writes, file for file (tested:
    test_studies), at about a quarter of the client's CPU (200 designs: 0.08 s against 0.30 s through
    xarray, which creates the ~40 arrays one by one; docs/benchmarks.md). Kept to what :func:`empty_dataset` holds: float, int, bool
    and string arrays, NaN / 0 / False / "" fill values, the data variables chunked by the batch.
    """
    try:
        from zarr.core.sync import sync
    except ImportError:
        return False
    sync(_create_arrays(str(out), ds, int(batch_size)))
    return True


def _array_spec(var, chunks: tuple, coords: str | None) -> tuple[dict, np.ndarray | None]:
    """(create_array keywords, data to write or None) of one variable as xarray writes it to zarr 3."""
    vals = var.values
    attrs = dict(var.attrs)
    if coords:
        attrs["coordinates"] = coords
    if vals.dtype == object:
        kw = {"dtype": str, "fill_value": ""}
        data = vals.astype(str)
        nonfill = bool((data != "").any())
    elif vals.dtype.kind == "f":
        attrs["_FillValue"] = _NAN_FILL_B64
        kw = {"dtype": vals.dtype, "fill_value": math.nan}
        data, nonfill = vals, bool((~np.isnan(vals)).any())
    else:  # int, bool: zarr's default fill value (0, False), no _FillValue
        kw = {"dtype": vals.dtype, "fill_value": vals.dtype.type(0)}
        data, nonfill = vals, bool(vals.any())
    kw.update(shape=vals.shape, chunks=chunks, attributes=attrs, dimension_names=list(var.dims))
    return kw, (data if nonfill else None)


async def _create_arrays(out: str, ds, batch_size: int) -> None:
    import asyncio

    import zarr.api.asynchronous as za

    g = await za.open_group(out, mode="w-", zarr_format=3, attributes=dict(ds.attrs))
    # each data variable names the non-dimension coordinates (the factors) it shares dims with, sorted
    aux = [c for c in ds.coords if c not in ds.dims]
    specs = {}
    for k, v in ds.coords.items():
        specs[k] = _array_spec(v.variable, v.shape, None)
    for k, v in ds.data_vars.items():
        names = " ".join(sorted(c for c in aux if set(ds[c].dims) <= set(v.dims))) or None
        specs[k] = _array_spec(v.variable, (batch_size,) + v.shape[1:], names)
    arrays = await asyncio.gather(*[g.create_array(k, **kw) for k, (kw, _) in specs.items()])
    await asyncio.gather(*[a.setitem(slice(None), specs[k][1]) for k, a in zip(specs, arrays)
                           if specs[k][1] is not None])


def open_store(out: Path):
    """The store as a Dataset (lazily loaded); InputError when it is not a study store."""
    import xarray as xr

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ds = xr.open_zarr(str(out), consolidated=False)
    except Exception as exc:  # noqa: BLE001 - zarr raises several types for a foreign/broken store
        raise InputError(f"{str(out)!r} is not a readable Zarr store ({type(exc).__name__}: {exc})",
                         "give the --out of an explore run") from None
    if ds.attrs.get("source") != "valvetrain-twin explore" or "done" not in ds:
        raise InputError(f"{str(out)!r} is a Zarr store but not an explore result", "give the --out of an explore run")
    return ds


def _batch_arrays(st_speeds: list[float], results: list[tuple[int, dict]]) -> tuple[slice, dict]:
    """The design slice of one finished batch (contiguous design indices) and its values per array."""
    results = sorted(results, key=lambda r: r[0])
    idx = [i for i, _ in results]
    a, b = idx[0], idx[-1] + 1
    if idx != list(range(a, b)):
        raise ValueError("a batch must be a contiguous range of designs")
    m, ns = len(idx), len(st_speeds)
    data = {}
    for k in RESPONSES:
        data[k] = np.array([r["scalars"].get(k, math.nan) for _, r in results], dtype=float)
    for k in PER_SPEED:
        arr = np.full((m, ns), np.nan)
        for j, (_, r) in enumerate(results):
            if r["per_speed"] is not None:
                arr[j] = r["per_speed"][k]
        data[k] = arr
    data["valid"] = np.array([r["valid"] for _, r in results], dtype=bool)
    data["reason"] = np.array([r["reason"][:500] for _, r in results], dtype=object)
    data["eval_s"] = np.array([r.get("eval_s", math.nan) for _, r in results], dtype=float)
    data["worker"] = np.array([str(r.get("worker", "")) for _, r in results], dtype=object)
    return slice(a, b), data


class _ChunkFiles:
    """A batch's chunks written as the store's own files, encoded as zarr 3 encodes them.

    Each finished batch is one chunk of every data array (``design`` chunks = the batch size), so a batch
    write is ~38 chunk files. Through zarr's asynchronous API that cost ~26 ms of client CPU a batch, most
    of it zarr's event loop and a thread hand-off per chunk (its zstd codec runs ``asyncio.to_thread``):
    about 2 ms of a 28 ms 1dof design, on the same 2 cores as the workers. Here a chunk is the array's
    codec chain applied directly, with the codec objects zarr itself uses (numcodecs ``Zstd`` and
    ``VLenUTF8``): the ``bytes`` codec (little-endian, C order) or ``vlen-utf8`` for strings, then
    ``zstd`` at the array's level; a chunk at the edge is the full chunk shape with the fill value
    outside the array, as zarr stores it; the file is written under a temporary name and renamed, so a
    cut write leaves the chunk as it was. Only for the metadata :func:`create_store` writes (checked per
    array at open: regular grid, ``/`` keys, those codecs); anything else goes through zarr. The files
    are those zarr writes, byte for byte (test_studies)."""

    _NUMERIC = {"float64": "<f8", "int64": "<i8", "bool": "|b1"}

    def __init__(self, out: str, names: list[str]):
        from numcodecs import VLenUTF8, Zstd

        self.out = Path(out)
        self.arrays = {}
        zstd: dict = {}
        for name in names:
            meta = json.loads((self.out / name / "zarr.json").read_text())
            grid, keys, codecs = meta["chunk_grid"], meta["chunk_key_encoding"], meta["codecs"]
            if (grid.get("name") != "regular" or keys.get("name") != "default"
                    or keys.get("configuration", {}).get("separator", "/") != "/" or len(codecs) != 2
                    or codecs[1].get("name") != "zstd" or codecs[1].get("configuration", {}).get("checksum")):
                raise ValueError(f"{name}: a layout this writer does not write")
            first, dtype = codecs[0], meta["data_type"]
            if dtype == "string" and first.get("name") == "vlen-utf8":
                kind = "str"
            elif dtype in self._NUMERIC and first.get("name") == "bytes" and \
                    first.get("configuration", {}).get("endian", "little") == "little":
                kind = self._NUMERIC[dtype]
            else:
                raise ValueError(f"{name}: data type {dtype} with {first.get('name')}")
            level = int(codecs[1]["configuration"].get("level", 0))
            if level not in zstd:
                zstd[level] = Zstd.from_config({"level": level, "checksum": False})
            fill = meta["fill_value"]
            if kind == "<f8":
                fill = float("nan") if fill == "NaN" else float(fill)
            self.arrays[name] = (tuple(meta["shape"]), tuple(grid["configuration"]["chunk_shape"]), kind, fill,
                                 zstd[level])
        self._vlen = VLenUTF8()
        self._dirs: set = set()

    def write(self, name: str, sel: slice, values: np.ndarray) -> None:
        shape, chunks, kind, fill, zstd = self.arrays[name]
        n = chunks[0]
        if sel.start % n or sel.stop - sel.start > n or any(c < s for c, s in zip(chunks[1:], shape[1:])):
            raise ValueError(f"{name}: designs {sel.start}-{sel.stop - 1} are not one chunk")
        if kind == "str":
            chunk = np.full(chunks, fill, dtype=object)
            chunk[:sel.stop - sel.start] = values
            raw = self._vlen.encode(chunk)
        else:
            chunk = np.full(chunks, fill, dtype=kind)
            chunk[:sel.stop - sel.start] = values
            raw = np.ascontiguousarray(chunk).tobytes()
        parts = [str(self.out), name, "c", str(sel.start // n)] + ["0"] * (len(chunks) - 1)
        d = os.path.join(*parts[:-1])
        if d not in self._dirs:
            os.makedirs(d, exist_ok=True)
            self._dirs.add(d)
        key = os.path.join(d, parts[-1])
        with open(key + ".part", "wb") as f:
            f.write(zstd.encode(raw))
        os.replace(key + ".part", key)


class BatchWriter:
    """Writes finished batches into an existing store (the client's side of a study).

    A batch's chunks are written as the store's files directly (:class:`_ChunkFiles`: ~1 ms of client
    CPU a batch of the 38 arrays, against ~26 ms through zarr 3's asynchronous API with the arrays opened
    once, ~45 ms when each write opened the group and ~150 ms through xarray's ``to_zarr(region=...)``;
    docs/benchmarks.md). Another layout: zarr 3's API; another zarr: xarray's region writes. The
    ``done`` flag is written after the data: a batch cut short before it is run again on ``--resume``.
    """

    def __init__(self, out: Path, st_speeds: list[float]):
        self.out = str(out)
        self.speeds = list(st_speeds)
        self._arrays: dict | None = None
        self._files: _ChunkFiles | None = None
        try:
            from zarr.core.sync import sync

            self._sync = sync
            self._arrays = sync(_open_arrays(self.out))
        except (ImportError, TypeError, ValueError, KeyError, AttributeError):   # another zarr: via xarray
            self._arrays = None
        if self._arrays is not None:
            try:
                self._files = _ChunkFiles(self.out, list(self._arrays))
            except (ImportError, OSError, ValueError, KeyError, TypeError):   # a layout of its own: zarr writes it
                self._files = None

    def write(self, results: list[tuple[int, dict]]) -> None:
        sel, data = _batch_arrays(self.speeds, results)
        m = sel.stop - sel.start
        if self._files is not None:
            try:
                for k, v in data.items():
                    self._files.write(k, sel, v)
                self._files.write("done", sel, np.ones(m, dtype=bool))     # the flag last
                return
            except ValueError:      # not one chunk (a batch size other than the store's): zarr writes it
                self._files = None
        if self._arrays is not None:
            vals = {k: (v.astype(str) if v.dtype == object else v) for k, v in data.items()}
            self._sync(_set_arrays(self._arrays, sel, vals))
            self._sync(_set_arrays(self._arrays, sel, {"done": np.ones(m, dtype=bool)}))   # the flag last
            return
        import xarray as xr

        dims = {k: ("design", "speed_rpm") if v.ndim == 2 else "design" for k, v in data.items()}
        _to_zarr(xr.Dataset({k: (dims[k], v) for k, v in data.items()}), self.out, region={"design": sel})
        # the flag last: a batch cut short before it is run again on --resume
        _to_zarr(xr.Dataset({"done": ("design", np.ones(m, dtype=bool))}), self.out, region={"design": sel})

    def close(self) -> None:
        self._arrays = None
        self._files = None


def write_batch(out: Path, st_speeds: list[float], results: list[tuple[int, dict]]) -> None:
    """Write one finished batch (contiguous design indices) into its region of the store."""
    BatchWriter(out, st_speeds).write(results)


async def _open_arrays(out: str) -> dict:
    """The store's arrays by name (zarr 3's asynchronous API)."""
    import asyncio

    import zarr.api.asynchronous as za

    g = await za.open_group(out, mode="r+")
    names = [k async for k in g.array_keys()]
    arrays = await asyncio.gather(*[g.getitem(k) for k in names])
    return dict(zip(names, arrays))


async def _set_arrays(arrays: dict, sel: slice, vals: dict) -> None:
    """Write ``vals`` (array name -> values) at ``sel`` of the opened arrays, concurrently."""
    import asyncio

    await asyncio.gather(*[arrays[k].setitem(sel, v) for k, v in vals.items()])


def fill(ds, results: list[tuple[int, dict]]):
    """``ds`` (from :func:`empty_dataset`) with the results [(design index, evaluate() dict)] put in, in memory."""
    for i, r in results:
        for k in RESPONSES:
            ds[k].values[i] = r["scalars"].get(k, math.nan)
        if r["per_speed"] is not None:
            for k in PER_SPEED:
                ds[k].values[i] = r["per_speed"][k]
        ds["valid"].values[i] = bool(r["valid"])
        ds["reason"].values[i] = r["reason"][:500]
        ds["eval_s"].values[i] = r.get("eval_s", math.nan)
        ds["worker"].values[i] = str(r.get("worker", ""))
        ds["done"].values[i] = True
    return ds


def write_whole(ds, out: Path) -> None:
    """Write a Dataset to a new Zarr store in one go."""
    try:
        _to_zarr(ds, out, mode="w-")
    except OSError as exc:
        raise InputError(f"{str(out)!r}: cannot write the store ({exc.strerror or exc})", "choose a writable path") from None
