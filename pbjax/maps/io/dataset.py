"""The pbjax dataset file: a :class:`Problems` batch saved as a versioned ``.npz`` (no pickles).

Format ``pbjax.problems``, version 1. A (zip-deflate compressed) ``.npz`` holding only numeric
arrays, so it loads with ``allow_pickle=False``:

============================  ===========================  =======================================
array                         dtype / shape                meaning
============================  ===========================  =======================================
``header``                    ``uint8[n]``                 UTF-8 JSON, see below
``occupancy_bits``            ``uint8[U, ceil(prod(S)/8)]`` the ``U`` distinct maps, each flattened
                                                           in C order and ``np.packbits``-ed
                                                           (big bit order; True = blocked)
``occupancy_index``           ``int32[B]``                 which distinct map each problem uses
``start``, ``goal``           ``int32[B, nd]``             cells
``extent``                    ``int32[B, nd]``             original map size
``optimal``, ``resolution``   ``float32[B]``
``map_id``, ``family_id``     ``int32[B]``
============================  ===========================  =======================================

The JSON header: ``{"format": "pbjax.problems", "version": 1, "batch": B, "shape": S,
"fields": {name: {"dtype": ..., "shape": [...]}}, "families": [...], "map_names": [...],
"metadata": {...}, "pbjax_version": ...}``; ``metadata`` is the caller's JSON-serialisable dict
(generator settings, seeds, provenance).

Problems that share a map (a scenario file's thousands of problems) store it once: the file
holds the distinct maps of the batch's table, and loading gives back a batch that shares them
(``Problems.maps`` + ``map_index``; one map per problem, no index, when every problem has its
own). Files written before the map table (same format and version) load the same way. Writes go
to a temporary file in the target folder, then ``os.replace`` it over the target, so a crash
never leaves a half-written file under the final name.
"""

from __future__ import annotations

import json
import os
import zipfile
from typing import Optional

import jax.numpy as jnp
import numpy as np

from pbjax.fileio import atomic_path
from pbjax.maps.io.common import MapFormatError, check_cells_free
from pbjax.types import Problems, make_problems

__all__ = ["DATASET_FORMAT", "DATASET_VERSION", "save_problems", "load_problems"]

DATASET_FORMAT = "pbjax.problems"
DATASET_VERSION = 1

_FIELDS = {  # name: (dtype, shape as a function of (B, nd))
    "start": ("int32", lambda b, nd: [b, nd]),
    "goal": ("int32", lambda b, nd: [b, nd]),
    "extent": ("int32", lambda b, nd: [b, nd]),
    "optimal": ("float32", lambda b, nd: [b]),
    "resolution": ("float32", lambda b, nd: [b]),
    "map_id": ("int32", lambda b, nd: [b]),
    "family_id": ("int32", lambda b, nd: [b]),
    "occupancy_index": ("int32", lambda b, nd: [b]),
}


def _dedup_maps(occ: np.ndarray):
    """``(bits[U, nbytes], index[M])`` for ``bool[M, *S]``: the distinct maps, first-seen order."""
    b = occ.shape[0]
    bits = np.packbits(occ.reshape(b, -1), axis=1)
    seen: dict = {}
    index = np.empty(b, np.int32)
    keep = []
    for i in range(b):
        key = bits[i].tobytes()
        j = seen.get(key)
        if j is None:
            j = seen[key] = len(keep)
            keep.append(i)
        index[i] = j
    return bits[keep], index


def save_problems(path, problems: Problems, metadata: Optional[dict] = None) -> None:
    """Saves a batch to ``path`` in the ``pbjax.problems`` v1 format (atomically).

    Args:
      path: target file (conventionally ``*.npz``; the name is used as given).
      problems: the batch.
      metadata: JSON-serialisable dict stored in the header (e.g. generator settings).

    Raises:
      TypeError: ``metadata`` is not JSON-serialisable.
    """
    path = os.fspath(path)
    b, shape = problems.batch_size, list(problems.shape)
    maps = np.asarray(problems.maps, dtype=bool)
    if problems.map_index is None:
        bits, index = _dedup_maps(maps)
    else:  # the table rows the problems use, each distinct map once
        used, rows = np.unique(np.asarray(problems.map_index), return_inverse=True)
        bits, row_index = _dedup_maps(maps if used.size == maps.shape[0] else maps[used])
        index = row_index[rows.reshape(-1)].astype(np.int32)
    arrays = {name: np.asarray(getattr(problems, name)).astype(dt) for name, (dt, _) in _FIELDS.items()
              if name != "occupancy_index"}
    arrays["occupancy_index"] = index
    from pbjax import __version__

    header = {
        "format": DATASET_FORMAT,
        "version": DATASET_VERSION,
        "batch": b,
        "shape": shape,
        "fields": {k: {"dtype": str(v.dtype), "shape": list(v.shape)} for k, v in arrays.items()},
        "families": list(problems.families),
        "map_names": list(problems.map_names),
        "metadata": {} if metadata is None else metadata,
        "pbjax_version": __version__,
    }
    try:
        text = json.dumps(header, allow_nan=True)
    except (TypeError, ValueError) as e:
        raise TypeError(f"metadata: must be JSON-serialisable ({e})") from None
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, header=np.frombuffer(text.encode("utf-8"), np.uint8), occupancy_bits=bits, **arrays)


def load_problems(path) -> tuple:
    """Loads a ``pbjax.problems`` file.

    Returns:
      ``(problems, metadata)``: a validated :class:`Problems` and the stored metadata dict.

    Raises:
      FileNotFoundError: no such file.
      MapFormatError: not a ``.npz``, not a ``pbjax.problems`` file, an unsupported version,
        missing or inconsistent arrays.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path!r}: no such file")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise MapFormatError(path, None, f"not a readable .npz dataset file ({e})") from None
    if "header" not in data:
        raise MapFormatError(path, None, f"no 'header' array: not a {DATASET_FORMAT} file")
    try:
        header = json.loads(data["header"].astype(np.uint8).tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise MapFormatError(path, None, f"bad JSON header ({e})") from None
    if not isinstance(header, dict) or header.get("format") != DATASET_FORMAT:
        got = header.get("format") if isinstance(header, dict) else type(header).__name__
        raise MapFormatError(path, None, f"format is {got!r}, expected {DATASET_FORMAT!r}")
    version = header.get("version")
    if version != DATASET_VERSION:
        raise MapFormatError(path, None, f"unsupported {DATASET_FORMAT} version {version!r}; "
                                         f"this pbjax reads version {DATASET_VERSION}")
    try:
        b, shape = int(header["batch"]), [int(s) for s in header["shape"]]
        families, map_names = tuple(header["families"]), tuple(header["map_names"])
        metadata = header["metadata"]
    except (KeyError, TypeError, ValueError) as e:
        raise MapFormatError(path, None, f"header misses or has a bad entry ({e})") from None
    nd = len(shape)
    if nd not in (2, 3) or b < 0:
        raise MapFormatError(path, None, f"bad batch {b} / shape {shape} in the header")
    for name, (dt, shp) in _FIELDS.items():
        a = data.get(name)
        if a is None:
            raise MapFormatError(path, None, f"missing array {name!r}")
        if str(a.dtype) != dt or list(a.shape) != shp(b, nd):
            raise MapFormatError(path, None, f"array {name!r} is {a.dtype}{list(a.shape)}, expected {dt}{shp(b, nd)}")
    n_cells = int(np.prod(shape))
    bits = data.get("occupancy_bits")
    if bits is None or bits.dtype != np.uint8 or bits.ndim != 2 or bits.shape[1] != -(-n_cells // 8):
        got = None if bits is None else f"{bits.dtype}{list(bits.shape)}"
        raise MapFormatError(path, None, f"array 'occupancy_bits' is {got}, expected uint8[U, {-(-n_cells // 8)}]")
    index = data["occupancy_index"]
    if b and (index.min() < 0 or index.max() >= bits.shape[0]):
        raise MapFormatError(path, None, "occupancy_index points outside occupancy_bits")
    maps = np.unpackbits(bits, axis=1, count=n_cells).view(bool).reshape([bits.shape[0]] + shape)
    try:
        # start/goal checked on the distinct maps; the batch keeps them as its table
        check_cells_free(maps, index, data["start"], data["goal"])
        own = bits.shape[0] == b and np.array_equal(index, np.arange(b))  # one map per problem
        problems = make_problems(
            jnp.asarray(maps), data["start"], data["goal"], map_index=None if own else index,
            extent=data["extent"], optimal=data["optimal"], resolution=data["resolution"], map_id=data["map_id"],
            family_id=data["family_id"], families=families, map_names=map_names, check_free=False,
        )
    except (ValueError, TypeError) as e:
        raise MapFormatError(path, None, f"inconsistent problems: {e}") from None
    return problems, metadata
