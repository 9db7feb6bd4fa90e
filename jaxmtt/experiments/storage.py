"""Deterministic, atomic result files.

* :func:`save_npz` writes a ``.npz`` archive whose bytes depend only on the arrays (fixed zip
  timestamps, sorted names), through a temporary file renamed into place, so a killed run never
  leaves a half-written result under the final name and the same trial always gives the same file.
* :func:`write_json` does the same for JSON documents, which are always standard JSON
  (RFC 8259): a value that is undefined (a NaN, e.g. the confidence half-width of a single
  trial) or infinite is written as ``null``, never as the non-standard tokens ``NaN`` or
  ``Infinity`` that strict readers (``jq``, JavaScript, many dashboards) reject.
"""

from __future__ import annotations

import io
import json
import math
import os
import tempfile
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

_EPOCH = (1980, 1, 1, 0, 0, 0)


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Atomically write ``data`` to ``path`` (temporary file in the same folder, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.lexists(tmp):
            os.unlink(tmp)
        raise


def fsync_dir(folder: str | os.PathLike) -> None:
    """Flush a folder's entries (a rename into it) to disk, where the platform allows it."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def npz_bytes(arrays: Mapping[str, np.ndarray]) -> bytes:
    """The bytes of an ``.npz`` archive of ``arrays``, independent of time and insertion order."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(arrays):
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            arr_buf = io.BytesIO()
            np.lib.format.write_array(
                arr_buf, np.ascontiguousarray(arrays[name]), allow_pickle=False
            )
            zf.writestr(info, arr_buf.getvalue())
    return buf.getvalue()


def save_npz(path: str | os.PathLike, arrays: Mapping[str, np.ndarray]) -> None:
    """Atomically write a deterministic ``.npz`` archive (readable by ``numpy.load``)."""
    write_bytes(Path(path), npz_bytes(arrays))


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float replaced by ``None`` (JSON ``null``), recursively.

    Numpy scalars and arrays become plain Python numbers and lists; tuples become lists.
    """
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def dumps_json(doc: Any, **kwargs: Any) -> str:
    """Standard JSON text of ``doc`` (non-finite floats as ``null``; see :func:`json_safe`)."""
    return json.dumps(json_safe(doc), allow_nan=False, **kwargs)


def write_json(path: str | os.PathLike, doc: Any) -> None:
    """Atomically write a standard JSON document (sorted keys, 2-space indent, ``null`` for NaN)."""
    text = dumps_json(doc, indent=2, sort_keys=True) + "\n"
    write_bytes(Path(path), text.encode())
