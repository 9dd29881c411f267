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
    "write_atomic",
    "write_bytes_atomic",
    "write_result",
    "write_run",
    "write_study",
    "open_result",
    "run_path",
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


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes | str, *,
                       fsync: bool = True) -> Path:
    """Write ``data`` (bytes, or text as UTF-8) to ``path`` through a unique temporary
    file in the same folder and a rename: a reader or a concurrent writer never sees
    a partial file, and a failure leaves neither a partial target nor a temporary."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(data, str):
        data = data.encode("utf-8")
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            if fsync:
                fh.flush()
                os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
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
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StorageError(
            f"cannot write {target}: cannot create directory {target.parent} ({_one_line(exc)})"
        ) from exc
    try:
        mode = target.stat().st_mode & 0o777
    except OSError:
        mode = 0o666 & ~_umask()

    fd, tmp_name = tempfile.mkstemp(suffix=".tmp", prefix=f".{target.name}.", dir=target.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        obj.to_netcdf(tmp, mode="w", engine=_ENGINE)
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
        if isinstance(exc, Exception) and not isinstance(exc, StorageError):
            raise StorageError(
                f"cannot write {target}: {type(exc).__name__}: {_one_line(exc)}"
            ) from exc
        raise
    _fsync_dir(target.parent)
    return target


def _sanitized_dataset(ds: xr.Dataset) -> xr.Dataset:
    out = ds.copy(deep=False)  # new Variable objects, attrs dicts copied
    out.attrs = netcdf_attrs(ds.attrs)
    for var in out.variables.values():
        var.attrs = netcdf_attrs(var.attrs)
    return out


def _stamp(attrs: Mapping[str, Any], kind: str) -> dict[str, Any]:
    stamped = dict(attrs)
    stamped[KIND_ATTR] = kind
    stamped[SCHEMA_ATTR] = int(SCHEMA_VERSION)
    return stamped


def _prepare(obj: xr.Dataset | xr.DataTree, kind: str) -> xr.Dataset | xr.DataTree:
    """A sanitized, kind-stamped copy of *obj*; *obj* itself is not modified."""
    if isinstance(obj, xr.DataTree):
        nodes: dict[str, xr.Dataset] = {}
        for node in obj.subtree:
            ds = _sanitized_dataset(node.to_dataset(inherit=False))
            if node is obj:
                ds.attrs = _stamp(ds.attrs, kind)
            nodes["/" if node is obj else node.relative_to(obj)] = ds
        return xr.DataTree.from_dict(nodes, name=obj.name)
    if isinstance(obj, xr.Dataset):
        ds = _sanitized_dataset(obj)
        ds.attrs = _stamp(ds.attrs, kind)
        return ds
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
            with xr.open_datatree(p, engine=_ENGINE, decode_timedelta=False) as tree:
                tree.load()
            return tree
        with xr.open_dataset(p, engine=_ENGINE, decode_timedelta=False) as ds:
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
    and '-' in the other parts become '-'. The spec hash makes the name unique.
    """
    name = "_".join(
        (
            _name_part("case", case),
            _name_part("scheme", scheme),
            _name_part("backend", backend),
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
