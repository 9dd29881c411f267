"""Reading and writing the harness's netCDF result files.

Every file the harness writes is one of these kinds -- ``run`` (one simulation,
an :class:`xarray.DataTree` whose root holds the particle snapshots and whose
optional child group ``probes`` holds the probe time series), ``checkpoint`` (the
state of a run part-way, a DataTree, :mod:`harness.checkpoint`), ``study``,
``comparison``, ``perf`` and ``crosscheck`` (each a flat :class:`xarray.Dataset`) -- and carries
two global attributes that say so: ``sph_harness_kind`` and
``sph_harness_schema`` (an int, :data:`SCHEMA_VERSION`).

Files are written atomically (:func:`write_atomic`): into a temporary file in
the target's directory, flushed to disk, then renamed onto the target, so a
completed result is never replaced by a half-written one and a failed write
leaves neither a partial file nor a stray temporary behind.

:func:`open_result` is the only reader; every problem with a file (missing, not
netCDF, truncated, not a harness result, wrong kind, too new) is a
:class:`~harness.errors.StorageError` with a one-line message naming the path.
"""

from __future__ import annotations

import datetime as _dt
import errno
import hashlib
import json
import math
import numbers
import os
import re
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from .errors import SpecError, StorageError

__all__ = [
    "SCHEMA_VERSION",
    "KIND_ATTR",
    "SCHEMA_ATTR",
    "KINDS",
    "netcdf_attrs",
    "cf_conform",
    "history_line",
    "TIME_UNITS",
    "write_atomic",
    "write_bytes_atomic",
    "check_writable",
    "write_error",
    "os_reason",
    "write_result",
    "write_run",
    "write_study",
    "open_result",
    "run_path",
    "backend_name_part",
    "safe_name",
    "check_finite",
]

#: Version of the result layout this harness writes and the newest it reads.
SCHEMA_VERSION = 1
KIND_ATTR = "sph_harness_kind"
#: kinds stored as a DataTree (groups); the others are flat Datasets
TREE_KINDS = ("run", "checkpoint")
SCHEMA_ATTR = "sph_harness_schema"
KINDS: tuple[str, ...] = ("run", "study", "comparison", "perf", "crosscheck", "checkpoint")

_ENGINE = "netcdf4"
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


# --------------------------------------------------------------------------
# attributes
# --------------------------------------------------------------------------

_BAD_NAME_CHARS = re.compile(r"[/\x00-\x1f\x7f]")


def _attr_name(key: Any) -> str:
    """A legal netCDF attribute name for *key* (no '/', no control characters,
    no leading/trailing blanks, starting with a letter, digit or underscore)."""
    name = _BAD_NAME_CHARS.sub("_", str(key)).strip()
    if not name:
        return "_"
    if not (name[0].isalnum() or name[0] == "_" or ord(name[0]) > 127):
        name = "_" + name
    return name


def _json_default(obj: Any) -> Any:
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (set, frozenset)):
        try:
            return sorted(obj)
        except TypeError:
            return list(obj)
    if isinstance(obj, (_dt.datetime, _dt.date, _dt.time)):
        return obj.isoformat()
    if isinstance(obj, np.datetime64):
        return str(obj)
    if isinstance(obj, bytes):
        return obj.decode("utf-8", "backslashreplace")
    if isinstance(obj, complex):
        return str(obj)
    return str(obj)  # Path, Enum, anything else: its readable form


def _to_json(value: Any) -> str:
    return json.dumps(value, default=_json_default, ensure_ascii=False)


def _is_real_number(v: Any) -> bool:
    return (
        isinstance(v, (numbers.Real, np.integer, np.floating))
        and not isinstance(v, (bool, np.bool_))
    )


def _numeric_array(seq: Any) -> np.ndarray | None:
    """*seq* as a 1-D int64 or float64 array when it is a non-empty flat
    sequence of real numbers (no bools) that fits those types; else None."""
    if isinstance(seq, np.ndarray):
        if seq.ndim != 1 or seq.size == 0:
            return None
        if seq.dtype.kind in "iu":
            if seq.dtype.kind == "u" and seq.size and int(seq.max()) > _INT64_MAX:
                return None
            return seq.astype(np.int64)
        if seq.dtype.kind == "f":
            return seq.astype(np.float64)
        return None
    items = list(seq)
    if not items or not all(_is_real_number(v) for v in items):
        return None
    if all(isinstance(v, (numbers.Integral, np.integer)) for v in items):
        if all(_INT64_MIN <= int(v) <= _INT64_MAX for v in items):
            return np.asarray([int(v) for v in items], dtype=np.int64)
        return None
    return np.asarray([float(v) for v in items], dtype=np.float64)


def _attr_value(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return int(bool(value))
    if isinstance(value, str):
        return value
    if isinstance(value, (numbers.Integral, np.integer)):
        iv = int(value)
        return iv if _INT64_MIN <= iv <= _INT64_MAX else str(iv)
    if isinstance(value, (numbers.Real, np.floating)):
        return float(value)
    if isinstance(value, bytes):
        return value.decode("utf-8", "backslashreplace")
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return _attr_value(value.item())
    if isinstance(value, (list, tuple, np.ndarray)):
        arr = _numeric_array(value)
        return arr if arr is not None else _to_json(value)
    if isinstance(value, (Mapping, set, frozenset)):
        return _to_json(value if not isinstance(value, Mapping) else dict(value))
    if isinstance(value, (_dt.datetime, _dt.date, _dt.time)):
        return value.isoformat()
    if isinstance(value, np.generic):  # complex, datetime64, str_ scalars...
        return str(value.item() if hasattr(value, "item") else value)
    return str(value)  # Path, Enum, complex, anything else


def netcdf_attrs(d: Mapping[Any, Any]) -> dict[str, Any]:
    """A netCDF-safe copy of the attribute mapping *d*.

    bool -> int 0/1; None -> ""; numpy scalars -> Python scalars; flat
    non-empty sequences of real numbers -> int64/float64 arrays (a one-element
    array reads back as a scalar, as netCDF does); dicts, other lists and
    tuples -> JSON strings; datetimes -> ISO strings; anything else -> ``str``.
    Keys become legal netCDF names ('/' and control characters -> '_'); keys
    that collide after that get a ``_2``, ``_3``... suffix.
    """
    out: dict[str, Any] = {}
    for key, value in d.items():
        name = base = _attr_name(key)
        n = 1
        while name in out:
            n += 1
            name = f"{base}_{n}"
        out[name] = _attr_value(value)
    return out


# --------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------

def _umask() -> int:
    try:
        with open("/proc/self/status", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return 0o022


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def os_reason(exc: BaseException) -> str:
    """The OS's words for an :class:`OSError` (``No space left on device``), else the
    exception's one-line text."""
    if isinstance(exc, OSError) and exc.errno is not None:
        return exc.strerror or os.strerror(exc.errno)
    return _one_line(exc) or type(exc).__name__


def _free_bytes(directory: Path) -> int | None:
    try:
        st = os.statvfs(directory)
    except (OSError, AttributeError):
        return None
    return int(st.f_bavail) * int(st.f_frsize)


def write_error(target: Path, exc: BaseException, needed: int = 0) -> StorageError:
    """One-line :class:`StorageError` for a failed write of ``target``: the OS reason,
    or, for a library that hides errno (netCDF: ``NetCDF: HDF error``), "No space left
    on device" when the folder has less free space than ``needed`` bytes (or none)."""
    if not (isinstance(exc, OSError) and exc.errno is not None):
        free = _free_bytes(target.parent)
        if free is not None and (free == 0 or free < needed):
            return StorageError(f"cannot write {target}: {os.strerror(errno.ENOSPC)}")
    return StorageError(f"cannot write {target}: {os_reason(exc)}")


def _make_dir(target: Path) -> None:
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StorageError(f"cannot write {target}: cannot create the folder "
                           f"{target.parent} ({os_reason(exc)})") from exc


def check_writable(directory: str | os.PathLike[str], *, create: bool = True) -> Path:
    """Prove that ``directory`` can be written (a small temporary file is written,
    flushed and removed), so a run refuses an unusable output folder before any
    computing; ``create`` makes the folder first, otherwise a folder that does not exist
    yet is judged by the nearest one above it that does. Raises a one-line
    :class:`StorageError`."""
    wanted = Path(directory)
    folder = wanted
    if create:
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StorageError(f"cannot write to {wanted}: {os_reason(exc)}") from exc
    else:
        while not folder.exists() and folder.parent != folder:
            folder = folder.parent
    if not folder.is_dir():
        raise StorageError(f"cannot write to {wanted}: {os.strerror(errno.ENOTDIR)}")
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=".sph-harness-probe.", suffix=".tmp", dir=folder)
        with os.fdopen(fd, "wb") as fh:
            fh.write(b"\0" * 4096)
            fh.flush()
            os.fsync(fh.fileno())
        if _free_bytes(folder) == 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    except OSError as exc:
        raise StorageError(f"cannot write to {wanted}: {os_reason(exc)}") from exc
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
    return wanted


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes | str, *,
                       fsync: bool = True) -> Path:
    """Write ``data`` (bytes, or text as UTF-8) to ``path`` through a unique temporary
    file in the same folder and a rename: a reader or a concurrent writer never sees
    a partial file, and a failure leaves neither a partial target nor a temporary.
    An OS failure is a one-line :class:`StorageError` naming ``path`` and the reason."""
    target = Path(path)
    _make_dir(target)
    if isinstance(data, str):
        data = data.encode("utf-8")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:
        raise write_error(target, exc, len(data)) from exc
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            if fsync:
                fh.flush()
                os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, target)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise write_error(target, exc, len(data)) from exc
        raise
    return target


def write_atomic(obj: xr.Dataset | xr.DataTree, path: str | os.PathLike[str]) -> Path:
    """Write *obj* (a Dataset or DataTree) to *path* as netCDF-4, atomically.

    The data go to a temporary ``.tmp`` file in the same directory, are fsynced,
    and the temporary is then renamed onto *path*. On any failure the temporary
    is removed and an existing *path* is left as it was; the failure is raised
    as a :class:`StorageError` (chained to the original exception), except for
    ``KeyboardInterrupt``/``SystemExit``, which propagate unchanged.
    Creates the parent directory. Returns *path* as a :class:`~pathlib.Path`.
    """
    if not isinstance(obj, (xr.Dataset, xr.DataTree)):
        raise StorageError(
            f"cannot write {path}: expected an xarray.Dataset or xarray.DataTree, "
            f"got {type(obj).__name__}"
        )
    target = Path(path)
    _make_dir(target)
    try:
        mode = target.stat().st_mode & 0o777
    except OSError:
        mode = 0o666 & ~_umask()

    # a file that cannot fit is refused before netCDF opens it: on a full disk the
    # library reports only "NetCDF: HDF error" and keeps the half-written file open
    needed = _nbytes(obj)
    free = _free_bytes(target.parent)
    if free is not None and free < needed:
        raise StorageError(f"cannot write {target}: {os.strerror(errno.ENOSPC)} "
                           f"(needs about {needed:,} bytes, {free:,} free)")
    try:
        fd, tmp_name = tempfile.mkstemp(suffix=".tmp", prefix=f".{target.name}.",
                                        dir=target.parent)
    except OSError as exc:
        raise write_error(target, exc, needed) from exc
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        obj.to_netcdf(tmp, mode="w", engine=_ENGINE,
                      unlimited_dims=_unlimited_dims(obj))
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except BaseException as exc:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass
        except OSError:
            pass
        if isinstance(exc, OSError) or (isinstance(exc, RuntimeError)
                                        and "NetCDF" in str(exc)):
            raise write_error(target, exc, needed) from exc
        if isinstance(exc, Exception) and not isinstance(exc, StorageError):
            raise StorageError(
                f"cannot write {target}: {type(exc).__name__}: {_one_line(exc)}"
            ) from exc
        raise
    _fsync_dir(target.parent)
    return target


def _nbytes(obj: xr.Dataset | xr.DataTree) -> int:
    """About how many bytes ``obj`` takes in a file (its arrays)."""
    try:
        if isinstance(obj, xr.DataTree):
            return int(sum(node.to_dataset(inherit=False).nbytes for node in obj.subtree))
        return int(obj.nbytes)
    except Exception:  # noqa: BLE001 - only a hint for the error message
        return 0


def _sanitized_dataset(ds: xr.Dataset) -> xr.Dataset:
    out = ds.copy(deep=False)  # new Variable objects, attrs dicts copied
    out.attrs = netcdf_attrs(ds.attrs)
    for var in out.variables.values():
        var.attrs = netcdf_attrs(var.attrs)
    return out


#: CF version the files follow (checked with the IOOS compliance checker, cf:1.8)
CF_CONVENTIONS = "CF-1.8"
#: units of the simulation-time coordinates ``time`` and ``snapshot_time``: seconds
#: of simulated time from the start of the run. CF wants a reference date on a time
#: coordinate; this one is nominal. Read with ``decode_times=False`` (as
#: :func:`open_result` does) to get the plain seconds back.
TIME_UNITS = "seconds since 1970-01-01 00:00:00"
TIME_CALENDAR = "proleptic_gregorian"
TIME_COORDS = ("time", "snapshot_time")
_INT32 = np.iinfo(np.int32)


def _utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat().replace(
        "+00:00", "Z")


def history_line(now: str | None = None) -> str:
    """``"<UTC time>: <command line>"``, the line a write adds to ``history``."""
    import shlex
    import sys

    argv = [str(a) for a in sys.argv] or ["python"]
    argv[0] = os.path.basename(argv[0]) or argv[0]
    return f"{now or _utc_now()}: {shlex.join(argv)}"


def _as_int32(var: xr.Variable) -> xr.Variable:
    """*var* as int32 when it is a (u)int64 variable whose values fit; else *var*."""
    if var.dtype.kind not in "iu" or var.dtype.itemsize < 8:
        return var
    data = np.asarray(var.values)
    if data.size and (int(data.min()) < _INT32.min or int(data.max()) > _INT32.max):
        return var
    out = var.copy(deep=False, data=data.astype(np.int32))
    out.encoding = {k: v for k, v in var.encoding.items() if k not in ("dtype", "_FillValue")}
    return out


def _time_dims(ds: xr.Dataset) -> list[str]:
    return [d for d in TIME_COORDS if d in ds.dims and d in ds.variables
            and ds.variables[d].attrs.get("standard_name") == "time"]


def _unlimited_dims(obj: xr.Dataset | xr.DataTree) -> Any:
    """The simulation-time dimensions, written as unlimited (record) dimensions: CF
    then takes the other dimensions' place left of them as intended (a per-group
    mapping for a DataTree, as its ``to_netcdf`` wants)."""
    if isinstance(obj, xr.DataTree):
        return {node.path: _time_dims(node.to_dataset(inherit=False)) for node in obj.subtree}
    return _time_dims(obj) if isinstance(obj, xr.Dataset) else None


def cf_conform(ds: xr.Dataset, kind: str, *, group: str | None = None,
               parent: Mapping[str, Any] | None = None) -> xr.Dataset:
    """*ds* made to pass the CF-1.8 checks (``docs/reports.md``, "File conventions").

    Globals: ``Conventions``, ``title``, ``date_created`` (kept when present),
    ``history`` (this write's UTC time and command line appended); a child *group*
    takes them from its *parent* so that it is a valid file on its own. Variables:
    int64 -> int32 (where the values fit), ``flag_values``/``flag_masks`` in the
    variable's type, a ``long_name`` where there is none, no ``_FillValue`` on the
    coordinate variables; ``time`` and ``snapshot_time`` get :data:`TIME_UNITS`,
    ``standard_name = "time"`` and ``axis = "T"``.
    """
    out = ds.copy(deep=False)
    for name in list(out.variables):
        var = out.variables[name]
        new = _as_int32(var)
        if new is not var:
            if name in out.coords:
                out = out.assign_coords({name: new})
            else:
                out[name] = new
    for name, var in out.variables.items():
        attrs = var.attrs
        for key in ("flag_values", "flag_masks"):
            if key in attrs and var.dtype.kind in "iu":
                attrs[key] = np.asarray(attrs[key]).astype(var.dtype)
        if "long_name" not in attrs and "standard_name" not in attrs:
            attrs["long_name"] = str(name).replace("_", " ")
        is_coord = name in out.dims and var.dims == (name,)
        if is_coord:
            var.encoding["_FillValue"] = None
        if (is_coord and name in TIME_COORDS and var.dtype.kind in "fiu"
                and attrs.get("units", "s") in ("s", TIME_UNITS)):
            attrs.update(units=TIME_UNITS, calendar=TIME_CALENDAR, standard_name="time",
                         axis="T")
    attrs = out.attrs
    src = dict(parent) if parent is not None else attrs
    now = _utc_now()
    attrs.setdefault("Conventions", src.get("Conventions", CF_CONVENTIONS))
    if "CF-" not in str(attrs["Conventions"]):
        attrs["Conventions"] = f"{attrs['Conventions']} {CF_CONVENTIONS}".strip()
    title = src.get("title") or f"sph-harness {kind} file"
    attrs.setdefault("title", f"{title}: group {group}" if group else title)
    attrs.setdefault("date_created", src.get("date_created", now))
    if parent is not None:
        attrs["history"] = str(parent.get("history", ""))
    else:
        old = str(attrs.get("history", "") or "").rstrip("\n")
        attrs["history"] = f"{old}\n{history_line(now)}" if old else history_line(now)
    return out


def _stamp(attrs: Mapping[str, Any], kind: str) -> dict[str, Any]:
    stamped = dict(attrs)
    stamped[KIND_ATTR] = kind
    stamped[SCHEMA_ATTR] = int(SCHEMA_VERSION)
    return stamped


def _prepare(obj: xr.Dataset | xr.DataTree, kind: str) -> xr.Dataset | xr.DataTree:
    """A sanitized, kind-stamped, CF-conforming copy of *obj* (see
    :func:`cf_conform`); *obj* itself is not modified."""
    if isinstance(obj, xr.DataTree):
        nodes: dict[str, xr.Dataset] = {}
        root_attrs: dict[str, Any] = {}
        for node in obj.subtree:
            ds = _sanitized_dataset(node.to_dataset(inherit=False))
            if node is obj:
                ds.attrs = _stamp(ds.attrs, kind)
                ds = cf_conform(ds, kind)
                root_attrs = ds.attrs
            else:
                group = node.relative_to(obj)
                ds = cf_conform(ds, kind, group=group, parent=root_attrs)
            nodes["/" if node is obj else node.relative_to(obj)] = ds
        return xr.DataTree.from_dict(nodes, name=obj.name)
    if isinstance(obj, xr.Dataset):
        ds = _sanitized_dataset(obj)
        ds.attrs = _stamp(ds.attrs, kind)
        return cf_conform(ds, kind)
    raise StorageError(
        f"cannot write a {kind} file: expected an xarray.Dataset or xarray.DataTree, "
        f"got {type(obj).__name__}"
    )


def write_result(obj: xr.Dataset | xr.DataTree, path: str | os.PathLike[str], kind: str) -> Path:
    """Stamp *obj* with ``sph_harness_kind=kind`` and the schema version,
    make every attribute (root, each group, each variable) netCDF-safe, and
    write it atomically. The caller's object is not modified."""
    if kind not in KINDS:
        raise StorageError(
            f"cannot write {path}: unknown result kind {kind!r} (expected one of {', '.join(KINDS)})"
        )
    if kind not in TREE_KINDS and isinstance(obj, xr.DataTree):
        raise StorageError(
            f"cannot write {path}: a {kind} file is a flat xarray.Dataset, got an xarray.DataTree"
        )
    try:
        prepared = _prepare(obj, kind)
    except StorageError:
        raise
    except Exception as exc:
        raise StorageError(
            f"cannot write {path}: {type(exc).__name__}: {_one_line(exc)}"
        ) from exc
    return write_atomic(prepared, path)


def write_run(tree_or_ds: xr.DataTree | xr.Dataset, path: str | os.PathLike[str]) -> Path:
    """Write one run (a DataTree, e.g. with a ``probes`` group, or a Dataset)."""
    return write_result(tree_or_ds, path, "run")


def write_study(ds: xr.Dataset, path: str | os.PathLike[str]) -> Path:
    """Write a study Dataset (error norms, orders, throughput over variants...)."""
    return write_result(ds, path, "study")


# --------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------

_NETCDF3_MAGIC = (b"CDF\x01", b"CDF\x02", b"CDF\x05")
_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"


def _looks_like_netcdf(path: Path) -> str | None:
    """None when *path* starts like netCDF-3 or HDF5 (netCDF-4); else why not."""
    with open(path, "rb") as fh:
        head = fh.read(8)
        if not head:
            return "empty file"
        if head[:4] in _NETCDF3_MAGIC or head == _HDF5_MAGIC:
            return None
        size = os.fstat(fh.fileno()).st_size
        offset = 512  # HDF5 allows a user block of 512 * 2**k bytes
        while offset + 8 <= size and offset <= 2**24:
            fh.seek(offset)
            if fh.read(8) == _HDF5_MAGIC:
                return None
            offset *= 2
    return "unrecognised file header"


def _read_global_attrs(path: Path) -> dict[str, Any]:
    import netCDF4  # the engine this module writes with

    with netCDF4.Dataset(path, mode="r") as nc:
        return {name: nc.getncattr(name) for name in nc.ncattrs()}


def _schema_of(path: Path, value: Any) -> int:
    if isinstance(value, np.ndarray) and value.size == 1:
        value = value.reshape(()).item()
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Integral, np.integer)):
        raise StorageError(
            f"{path}: invalid {SCHEMA_ATTR} {value!r} (expected a positive integer)"
        )
    schema = int(value)
    if schema < 1:
        raise StorageError(f"{path}: invalid {SCHEMA_ATTR} {schema} (expected a positive integer)")
    if schema > SCHEMA_VERSION:
        raise StorageError(
            f"{path}: written with {SCHEMA_ATTR} {schema}, newer than the supported "
            f"{SCHEMA_VERSION}; upgrade sph-harness to read it"
        )
    return schema


def open_result(
    path: str | os.PathLike[str], kind: str | None = None
) -> xr.Dataset | xr.DataTree:
    """Open a harness result file, load it into memory and close it.

    Returns an :class:`xarray.DataTree` for a ``run`` file and an
    :class:`xarray.Dataset` for ``study``, ``comparison`` and ``perf`` files.
    With *kind* given, a file of any other kind is refused. Every problem is a
    :class:`StorageError` with a one-line message naming *path*.
    """
    p = Path(path)
    if kind is not None and kind not in KINDS:
        raise StorageError(
            f"{p}: cannot open as unknown result kind {kind!r} (expected one of {', '.join(KINDS)})"
        )
    if not p.exists():
        raise StorageError(f"{p}: no such file")
    if p.is_dir():
        raise StorageError(f"{p}: is a directory, not a result file")
    try:
        why_not = _looks_like_netcdf(p)
    except OSError as exc:
        raise StorageError(f"{p}: cannot read ({_one_line(exc.strerror or exc)})") from exc
    if why_not is not None:
        raise StorageError(f"{p}: not a netCDF/HDF5 file ({why_not})")

    try:
        attrs = _read_global_attrs(p)
    except Exception as exc:
        raise StorageError(
            f"{p}: netCDF/HDF5 file is corrupt or truncated ({_one_line(exc)})"
        ) from exc

    if KIND_ATTR not in attrs:
        raise StorageError(
            f"{p} is a netCDF file but not an sph-harness result (no {KIND_ATTR} attribute)"
        )
    actual = attrs[KIND_ATTR]
    if isinstance(actual, bytes):
        actual = actual.decode("utf-8", "replace")
    if not isinstance(actual, str) or actual not in KINDS:
        raise StorageError(
            f"{p}: unknown {KIND_ATTR} {actual!r} (expected one of {', '.join(KINDS)})"
        )
    if kind is not None and actual != kind:
        raise StorageError(f"{p}: is a {actual} file, expected a {kind} file")
    if SCHEMA_ATTR not in attrs:
        raise StorageError(f"{p}: sph-harness {actual} file without a {SCHEMA_ATTR} attribute")
    _schema_of(p, attrs[SCHEMA_ATTR])

    try:
        if actual in TREE_KINDS:
            with xr.open_datatree(p, engine=_ENGINE, decode_timedelta=False,
                                 decode_times=False) as tree:
                tree.load()
            return tree
        with xr.open_dataset(p, engine=_ENGINE, decode_timedelta=False,
                             decode_times=False) as ds:
            ds.load()
        return ds
    except Exception as exc:
        raise StorageError(
            f"{p}: netCDF/HDF5 file is corrupt or truncated ({type(exc).__name__}: {_one_line(exc)})"
        ) from exc


# --------------------------------------------------------------------------
# names and checks
# --------------------------------------------------------------------------

_UNSAFE_NAME_CHARS = re.compile(r"[^A-Za-z0-9_.-]+")


def safe_name(text: str) -> str:
    """``text`` usable in a file name: each run of characters other than letters,
    digits, ``_``, ``.`` and ``-`` becomes one ``-``, leading and trailing ``-`` go
    (``pysph:scheme=edac`` -> ``pysph-scheme-edac``)."""
    return _UNSAFE_NAME_CHARS.sub("-", str(text)).strip("-")


def _name_part(field: str, value: Any) -> str:
    text = _UNSAFE_NAME_CHARS.sub("-", str(value)).strip("-.")
    if not text:
        raise SpecError(f"{field} must be a non-empty name usable in a file name, got {value!r}")
    return text


def _dp_part(dp: Any) -> str:
    try:
        x = float(dp)
    except (TypeError, ValueError):
        raise SpecError(f"dp must be a finite positive number, got {dp!r}") from None
    if isinstance(dp, bool) or not math.isfinite(x) or x <= 0.0:
        raise SpecError(f"dp must be a finite positive number, got {dp!r}")
    # 0.005 -> "0p005", 1e-05 -> "1em05", 2.5e+10 -> "2p5e10"
    return f"{x:g}".replace(".", "p").replace("-", "m").replace("+", "")


#: at most this many characters of a backend label's options go into a file name
_LABEL_OPTIONS_CHARS = 48


def backend_name_part(label: str) -> str:
    """The part of a file name that stands for a backend label: the name alone for a
    label without options (``numba``), else the name, the options made filename-safe
    (at most 48 characters of them) and the first 8 hex digits of the SHA-256 of the
    label, so two labels never share a name (``dualsphysics-piston-wavegen-3f2a9c1e``).
    Give it the label in its canonical form (:func:`harness.registry.canonical_label`)."""
    text = str(label).strip()
    name, sep, options = text.partition(":")
    if not sep:
        return _name_part("backend", name)
    opts = _UNSAFE_NAME_CHARS.sub("-", options.replace(":", "-").replace("=", "-"))
    opts = opts.strip("-.")[:_LABEL_OPTIONS_CHARS].strip("-.")
    digest = hashlib.sha256(text.encode()).hexdigest()[:8]
    return "-".join(p for p in (_name_part("backend", name), opts, digest) if p)


def run_path(
    out_dir: str | os.PathLike[str],
    case: str,
    scheme: str,
    dp: float,
    backend: str,
    spec_hash: str,
) -> Path:
    """``out_dir / "{case}_{scheme}_{backend}_dp{dp}_{spec_hash}.nc"``.

    dp is written with ``:g`` and made filename-safe ('.' -> 'p', '-' -> 'm',
    so 0.005 -> ``dp0p005``); characters other than letters, digits, '_', '.'
    and '-' in the other parts become '-'. The spec hash makes the name unique;
    ``backend`` is a backend label, written by :func:`backend_name_part`.
    """
    name = "_".join(
        (
            _name_part("case", case),
            _name_part("scheme", scheme),
            backend_name_part(backend),
            "dp" + _dp_part(dp),
            _name_part("spec_hash", spec_hash),
        )
    )
    return Path(out_dir) / f"{name}.nc"


def check_finite(ds: xr.Dataset | xr.DataTree) -> list[str]:
    """Names of data variables holding NaN or +-inf (floating/complex only).

    For a DataTree, variables of child groups are named by their path
    (``"probes/u"``); root variables by their bare name.
    """
    if isinstance(ds, xr.DataTree):
        bad: list[str] = []
        for node in ds.subtree:
            prefix = "" if node is ds else node.relative_to(ds) + "/"
            local = node.to_dataset(inherit=False)
            bad.extend(prefix + name for name in check_finite(local))
        return bad
    bad = []
    for name, var in ds.data_vars.items():
        if var.dtype.kind not in "fc":
            continue
        if var.size and not bool(np.isfinite(var.data).all()):
            bad.append(str(name))
    return bad
