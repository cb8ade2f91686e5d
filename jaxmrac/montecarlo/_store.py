r"""The study store: a folder holding one zarr group (written through xarray) and two JSON files.

    store/
      results.zarr/               the study as an xarray Dataset over ``run``: the sampled
                                  values (written when the store is created), every metric
                                  (written chunk by chunk; NaN, or status -1, until then)
      jaxmrac_study.json          the study's specification (`_study.specification`)
      done/<c>                    one empty marker per chunk written (its index)

**Nothing is lost, nothing is half there.** A chunk's metrics are written into their region of
the zarr arrays (zarr chunks are aligned with the study's chunks, so a region write touches
only its own files), and *then* the chunk is recorded by its marker ``done/<c>``, created
atomically (written under a temporary name, then `os.replace`); one marker per chunk, so
several processes (the Dask workers of `run(..., executor=client)`) record their chunks without
a shared file to race on. A study killed at any moment
leaves every recorded chunk complete; a chunk it was writing is not recorded, so a rerun writes
it again (with the same values: the runs are deterministic). This holds for a killed process
(SIGKILL, a crash): the files are not fsynced, so after a power loss or on a filesystem that
reorders writes a marked chunk could still be incomplete. A store being created carries a
marker file until its specification is written, so an interrupted creation is started afresh;
a folder that holds a different study (its specification differs) or anything else is refused.

Everything in the store is plain arrays and JSON: opening it (`open_study`, `xarray.open_zarr`)
runs no code.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import threading
from pathlib import Path

import numpy as np

SPEC = "jaxmrac_study.json"
DONE = "done"
ZARR = "results.zarr"
CREATING = ".jaxmrac_creating"  # present while a store is being created


def _atomic_json(path: Path, obj) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(obj, f, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class Store:
    """An open study store (`open_store`); `creating`: the thread that is still writing a new
    store's arrays (`open_store(..., background=True)`), waited for before the store is used."""

    def __init__(self, path: Path, spec: dict, creating: _Creation | None = None):
        self.path = path
        self.spec = spec
        self._creating = creating

    def ready(self) -> None:
        """Wait until a store created in the background is complete (its errors raised here)."""
        if self._creating is not None:
            creating, self._creating = self._creating, None
            creating.join()

    def abandon(self) -> None:
        """Wait for a store created in the background, its own error dropped (the caller is
        raising another)."""
        try:
            self.ready()
        except Exception:
            pass

    def done(self) -> set[int]:
        if self._creating is not None:
            return set()  # (a store still being created has no chunk written)
        return done_chunks(self.path)

    def write(self, c: int, lo: int, hi: int, metrics: dict) -> None:
        """Write chunk `c` (runs `lo:hi`), then record it as done (atomically)."""
        self.ready()
        import xarray as xr

        ds = xr.Dataset({k: (("run",), np.asarray(v)) for k, v in metrics.items()})
        ds.to_zarr(self.path / ZARR, region={"run": slice(lo, hi)}, mode="r+",
                   consolidated=False)  # fmt: skip
        mark_done(self.path, c)

    def read(self):
        self.ready()
        return open_study(self.path)


class _Creation(threading.Thread):
    """`_create` on a thread of its own: a new store's arrays are written (xarray and zarr
    imported, 0.6–1 s in a fresh process) while the study's first chunk compiles, which runs
    on one core and releases the GIL. `join` raises what `_create` raised."""

    def __init__(self, *args):
        super().__init__(name="jaxmrac-store", daemon=False)
        self._create_args, self._error = args, None
        self.start()

    def run(self):
        try:
            _create(*self._create_args)
        except BaseException as e:  # (raised again in the thread that waits)
            self._error = e

    def join(self, timeout=None):
        super().join(timeout)
        if self._error is not None:
            error, self._error = self._error, None
            if isinstance(error, OSError):
                raise _unwritable(self._create_args[0], error) from None
            raise error


def done_chunks(path) -> set[int]:
    """The chunks recorded as written in the store at `path`."""
    d = Path(path) / DONE
    return {int(p.name) for p in d.iterdir() if p.name.isdigit()} if d.is_dir() else set()


def mark_done(path, c: int) -> None:
    """Record chunk `c` as written (atomically: a temporary file renamed to its marker)."""
    d = Path(path) / DONE
    fd, tmp = tempfile.mkstemp(dir=d, prefix=f".{int(c)}", suffix=".tmp")
    os.close(fd)
    os.replace(tmp, d / str(int(c)))


def _path(store) -> Path:
    """`store` as a folder path (``~`` expanded), or an error."""
    if isinstance(store, bytes) or not isinstance(store, (str, os.PathLike)):
        raise ValueError(f"store must be a folder path (str or os.PathLike), got {store!r}")
    return Path(store).expanduser()


def _spec_of(path: Path) -> dict:
    """The specification a store holds, or an error saying the store is damaged."""
    try:
        spec = json.loads((path / SPEC).read_text())
    except (OSError, ValueError) as e:
        raise ValueError(
            f"store={str(path)!r} is damaged: its {SPEC} cannot be read ({e}); give a new folder"
        ) from None
    if not isinstance(spec, dict) or not (path / ZARR).is_dir():
        raise ValueError(
            f"store={str(path)!r} is damaged: its {SPEC} or its {ZARR} is not what jaxmrac "
            "wrote; give a new folder"
        )
    return spec


def written_chunk_size(store) -> int | None:
    """The chunk size of the study a store at `store` holds (None: no study there yet, or
    not one this function can read; `open_store` then says what is wrong)."""
    path = _path(store)
    if not (path / SPEC).is_file():
        return None
    try:
        size = _spec_of(path).get("chunk_size")
    except ValueError:  # (a damaged store: open_store names it)
        return None
    return size if isinstance(size, int) and size > 0 else None


def open_store(store, spec: dict, values: dict, names, units=None, background=False) -> Store:
    """Create the store for study `spec`, or open it to resume; refuse another study's.
    `background`: write a new store's arrays on a thread (`Store.ready` waits for them); the
    folder and its creation marker are made here, so that a folder that cannot be written is
    an error before anything runs."""
    path = _path(store)
    if path.exists() and not path.is_dir():
        raise ValueError(f"store={str(path)!r} is a file; give a folder (new or of this study)")
    if (path / SPEC).exists():
        theirs = _spec_of(path)
        mine = json.loads(json.dumps(spec, sort_keys=True))
        if "system_hash_version" not in theirs:  # (written before the version: same hash of a
            mine.pop("system_hash_version", None)  # ClosedLoop, an older one of a make)
        if theirs != mine:
            diff = sorted(k for k in set(theirs) | set(mine) if theirs.get(k) != mine.get(k))
            if diff == ["chunk_size"]:  # (the same runs: only written in other chunks)
                raise ValueError(
                    f"store={str(path)!r} holds this study written in chunks of "
                    f"{theirs['chunk_size']} runs, not {mine['chunk_size']}: to resume it, pass "
                    f"chunk_size={theirs['chunk_size']} (or leave chunk_size out, which takes "
                    "the store's)"
                )
            old = (", or this study written by an earlier jaxmrac, whose hash of a make function"
                   " covered its pickle only (the two cannot be told apart)")  # fmt: skip
            raise ValueError(
                f"store={str(path)!r} holds a different study (it differs in {diff})"
                + (old if diff == ["system"] and "system_hash_version" not in theirs else "")
                + "; give a new folder, or delete that one (its results stay readable with "
                "jaxmrac.montecarlo.open_study)"
            )
        _update_units(path, units or {})
        return Store(path, spec)
    if path.exists() and any(path.iterdir()):
        if not (path / CREATING).exists():
            raise ValueError(
                f"store={str(path)!r} is a folder that holds something else; give a new or empty "
                "folder"
            )
        shutil.rmtree(path)  # an interrupted creation (our marker, no specification): afresh
    try:
        path.mkdir(parents=True, exist_ok=True)
        (path / CREATING).touch()
        if not background:
            _create(path, spec, values, names, units or {})
    except OSError as e:  # (an unwritable or impossible folder: before anything runs)
        raise _unwritable(path, e) from None
    if background:
        return Store(path, spec, _Creation(path, spec, values, names, units or {}))
    return Store(path, spec)


def _unwritable(path: Path, e: OSError) -> ValueError:
    return ValueError(
        f"store={str(path)!r} cannot be created ({e.strerror or e}); give a folder you can write"
    )


def _create(path: Path, spec, values, names, units):
    """Write a new store's arrays (the samples; the metrics NaN, status -1), then its
    specification; `path` and its creation marker exist already."""
    import xarray as xr

    n, chunk = spec["n"], spec["chunk_size"]
    data, enc = {}, {}
    attrs = {k: {"units": u} for k, u in units.items() if u}  # (display strings: "rad² s")
    for k, v in values.items():
        dims = ("run",) + tuple(f"{k}_{i}" for i in range(v.ndim - 1))
        data[k] = (dims, np.asarray(v, dtype=float), attrs.get(k, {}))
    for k in names:
        if k == "status":
            data[k] = (("run",), np.full(n, -1, np.int32))
        else:
            data[k] = (("run",), np.full(n, np.nan), attrs.get(k, {}))
        enc[k] = {"chunks": (chunk,)}
    ds = xr.Dataset(data, coords={"run": np.arange(n)})
    ds.to_zarr(path / ZARR, mode="w", encoding=enc, consolidated=False)
    (path / DONE).mkdir()
    _atomic_json(path / SPEC, spec)  # its presence means the store is complete
    (path / CREATING).unlink()


def _update_units(path: Path, units: dict) -> None:
    """Set the stored variables' ``units`` attributes to `units` where they differ (a store
    resumed after a component's unit was corrected, or written before units were kept): the
    units label the results and are not part of the study's identity."""
    import xarray as xr
    import zarr

    with xr.open_zarr(path / ZARR, consolidated=False, chunks=None) as ds:
        stale = {k for k in ds.data_vars if ds[k].attrs.get("units") != units.get(k)}
    if stale:
        group = zarr.open_group(str(path / ZARR), mode="r+")
        for k in stale:
            if units.get(k):
                group[k].attrs["units"] = units[k]
            else:
                group[k].attrs.pop("units", None)


def open_study(store):
    """The `Study` in a store (complete or not: runs of chunks not recorded as written, also
    one whose write was cut off part-way, have NaN metrics and status -1). Reads arrays and
    JSON only."""
    import xarray as xr

    from ._study import Study

    path = _path(store)
    if not (path / SPEC).exists():
        raise ValueError(f"store={str(path)!r} holds no jaxmrac study ({SPEC} missing)")
    spec = _spec_of(path)
    try:
        # (chunks=None: NumPy arrays read once, not Dask arrays computed one by one, whose
        # first compute imports distributed to look for a client, 0.2 s)
        with xr.open_zarr(path / ZARR, consolidated=False, chunks=None) as ds:
            samples = {k: np.asarray(ds[k].values) for k in spec["names"]}
            metrics = {k: np.asarray(ds[k].values) for k in spec["metrics"]}
            units = {k: str(ds[k].attrs["units"]) for k in (*samples, *metrics)
                     if "units" in ds[k].attrs}  # fmt: skip
    except (OSError, KeyError, ValueError) as e:
        raise ValueError(
            f"store={str(path)!r} is damaged: its arrays cannot be read ({type(e).__name__}: "
            f"{e}); give a new folder"
        ) from None
    metrics["status"] = metrics["status"].astype(np.int32)
    # a chunk counts once its marker is written (after all its arrays): a chunk whose write
    # was cut off part-way reads as not run, whatever part of it reached the arrays
    n, chunk = spec["n"], spec["chunk_size"]
    done = done_chunks(path)
    written = np.zeros(n, bool)
    for c in done:
        written[c * chunk : (c + 1) * chunk] = True
    if not written.all():
        for k, v in metrics.items():
            v[~written] = -1 if k == "status" else np.nan
    return Study(samples, metrics, spec, units)
