"""Datasets for learned planners: labelling a batch of problems, augmentation, splits, batches.

A :class:`Dataset` is a dict of numpy arrays with a leading map axis ``N``, the movement model
its labels follow and a small JSON ``meta`` dict (label settings, name tables). It always holds the arrays of its
:class:`pbjax.Problems` (``occupancy``, ``start``, ``goal``, ...); the label fields are added by
:func:`augment`, which computes only what is missing, so an existing dataset gains features
or labels without regenerating its maps.

Fields (added by :func:`augment`, each from the ones before it):

- ``cost_to_go: float32[N, *S]`` exact cost to the goal (inf = unreachable);
- ``labels: bool[N, *S, K]`` multi-hot optimal moves at every cell;
- ``traj_cells: int32[N, L+1, nd]``, ``traj_actions: int32[N, L]``, ``traj_mask: bool[N, L]``,
  ``traj_length: int32[N]``, ``traj_reached: bool[N]`` optimal start-to-goal trajectories;
- ``feat_<name>: [N, L, ...]`` per-step features (:data:`pbjax.train.label.FEATURE_NAMES`)
  at the trajectory's cells (the global map is ``occupancy``).
"""

from __future__ import annotations

import dataclasses
import zipfile
from pathlib import Path
from typing import Iterator, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from pbjax.fileio import atomic_path
from pbjax.moves import MOVINGAI, MovementModel, as_movement
from pbjax.train import label as L
from pbjax.types import Problems, make_problems

__all__ = [
    "Dataset",
    "FIELDS",
    "from_problems",
    "augment",
    "save_dataset",
    "load_dataset",
    "augment_file",
    "split_indices",
    "batches",
    "generate_dataset",
]

PROBLEM_KEYS = ("occupancy", "start", "goal", "extent", "optimal", "resolution", "map_id", "family_id")
FIELDS = ("cost_to_go", "labels", "trajectories", "features")
_FIELD_KEYS = {
    "cost_to_go": ("cost_to_go",),
    "labels": ("labels",),
    "trajectories": ("traj_cells", "traj_actions", "traj_mask", "traj_length", "traj_reached"),
    "features": tuple(f"feat_{n}" for n in L.FEATURE_NAMES),
}
_REQUIRES = {"cost_to_go": (), "labels": ("cost_to_go",), "trajectories": ("labels",), "features": ("trajectories",)}


@dataclasses.dataclass(frozen=True)
class Dataset:
    """Arrays with a leading map axis ``N``, JSON-serialisable ``meta`` and the movement model.

    ``movement`` is the model of the labels and the start/goal sampling (a
    :class:`pbjax.moves.MovementModel` with a concrete connectivity); ``meta`` holds ``tol``,
    ``max_len``, ``view``, ``families`` and ``map_names`` (the name tables of ``family_id`` /
    ``map_id``).
    """

    arrays: dict
    meta: dict
    movement: MovementModel

    def __post_init__(self):
        missing = [k for k in PROBLEM_KEYS if k not in self.arrays]
        if missing:
            raise ValueError(f"arrays: a dataset needs the problem arrays {missing}")
        n = {k: int(v.shape[0]) for k, v in self.arrays.items()}
        if len(set(n.values())) > 1:
            raise ValueError(f"arrays: leading axes differ: {n}")
        if not isinstance(self.movement, MovementModel):
            raise TypeError(f"movement: expected a pbjax.moves.MovementModel, got {self.movement!r}")
        for key, table in (("family_id", "families"), ("map_id", "map_names")):
            names = list(self.meta.get(table) or ())
            ids = np.asarray(self.arrays[key])
            bad = (ids < 0) | (ids >= len(names)) if names else ids < 0
            if bad.any():
                i = int(np.argmax(bad))
                raise ValueError(f"arrays[{key!r}]: map {i} has {key} {int(ids[i])}, outside meta[{table!r}] "
                                 f"({len(names)} names: {names[:5]})")

    def __len__(self) -> int:
        return int(self.arrays["occupancy"].shape[0])

    def __getitem__(self, key):
        return self.arrays[key]

    def __contains__(self, key) -> bool:
        return key in self.arrays

    @property
    def shape(self) -> tuple:
        return tuple(self.arrays["occupancy"].shape[1:])

    def fields(self) -> list[str]:
        """Label fields present."""
        return [f for f in FIELDS if all(k in self.arrays for k in _FIELD_KEYS[f])]

    def problems(self) -> Problems:
        """The dataset's maps, starts and goals as a :class:`pbjax.Problems` batch."""
        a = self.arrays
        return make_problems(
            a["occupancy"], a["start"], a["goal"], extent=a["extent"], optimal=a["optimal"], resolution=a["resolution"],
            map_id=a["map_id"], family_id=a["family_id"], families=tuple(self.meta.get("families", ())),
            map_names=tuple(self.meta.get("map_names", ())), check_free=False,
        )

    def take(self, idx) -> "Dataset":
        """The maps at ``idx`` (an int array or slice)."""
        return Dataset({k: v[idx] for k, v in self.arrays.items()}, dict(self.meta), self.movement)


def from_problems(
    problems: Problems,
    *,
    fields: Sequence[str] = ("cost_to_go", "labels"),
    movement: MovementModel = MOVINGAI,
    tol: float = L.DEFAULT_TOL,
    max_len: int | None = None,
    view: int = 5,
    chunk: int = 256,
) -> Dataset:
    """Labels a batch of problems.

    Args:
      problems: the maps with start and goal.
      fields: which of :data:`FIELDS` to compute (their prerequisites are added too).
      movement: the movement model of the labels (``unit_cost``: every move costs 1, the GPPN
        paper's model, instead of its Euclidean length).
      tol: optimality tolerance of :func:`pbjax.train.label.dense_labels`.
      max_len: trajectory pad length; default ``4 * max(S)``.
      view: local view side for the features.
      chunk: maps labelled per compiled call (bounds memory).
    """
    meta = {
        "tol": float(tol),
        "max_len": int(max_len if max_len is not None else 4 * max(problems.shape)),
        "view": int(view),
        "families": list(problems.families),
        "map_names": list(problems.map_names),
    }
    arrays = {k: np.asarray(getattr(problems, k)) for k in PROBLEM_KEYS}
    return augment(Dataset(arrays, meta, as_movement(movement).resolve(problems.ndim)), fields, chunk=chunk)


def _compute(field: str, part: dict, meta: dict, movement: MovementModel) -> dict:
    occ = jnp.asarray(part["occupancy"])
    if field == "cost_to_go":
        return {"cost_to_go": L.cost_to_go(occ, part["goal"], movement=movement)}
    if field == "labels":
        return {"labels": L.dense_labels(occ, part["cost_to_go"], movement=movement, tol=meta["tol"])}
    if field == "trajectories":
        t = L.optimal_trajectories(part["labels"], part["start"], part["goal"], max_len=meta["max_len"], movement=movement)
        return {f"traj_{k}": v for k, v in t.items()}
    if field == "features":
        pos = jnp.asarray(part["traj_cells"])[:, :-1]
        f = L.step_features(occ, pos, part["goal"], view=meta["view"], movement=movement)
        return {f"feat_{k}": v for k, v in f.items()}
    raise ValueError(f"fields: unknown field {field!r}; valid: {', '.join(FIELDS)}")


def augment(ds: Dataset, fields: Sequence[str], *, chunk: int = 256, overwrite: bool = False, **meta_updates) -> Dataset:
    """Adds label fields to a dataset without touching its maps.

    Args:
      ds: the dataset.
      fields: names from :data:`FIELDS`; prerequisites are computed first when missing.
      chunk: maps per compiled call.
      overwrite: recompute fields that are already present.
      **meta_updates: settings for the new fields (e.g. ``view=7`` or ``max_len=300``); a
        setting that would change an existing field needs ``overwrite=True``.

    Returns:
      A new :class:`Dataset` with the extra arrays.
    """
    for f in fields:
        if f not in FIELDS:
            raise ValueError(f"fields: unknown field {f!r}; valid: {', '.join(FIELDS)}")
    order: list[str] = []

    def need(f):
        for r in _REQUIRES[f]:
            if r not in ds.fields() or (overwrite and r in fields):
                need(r)
        if f not in order:
            order.append(f)

    for f in fields:
        if overwrite or f not in ds.fields():
            need(f)
    order = [f for f in FIELDS if f in order]
    meta = dict(ds.meta)
    for k, v in meta_updates.items():
        if k not in ("tol", "max_len", "view"):
            raise ValueError(f"{k}: not a label setting (valid: tol, max_len, view)")
        meta[k] = v
    arrays = dict(ds.arrays)
    n = len(ds)
    for f in order:
        parts = []
        for lo in range(0, n, chunk):
            part = {k: v[lo : lo + chunk] for k, v in arrays.items()}
            parts.append(jax.device_get(_compute(f, part, meta, ds.movement)))
        for k in _FIELD_KEYS[f]:
            arrays[k] = np.concatenate([p[k] for p in parts], 0)
    return Dataset(arrays, meta, ds.movement)


def save_dataset(path, ds: Dataset) -> Path:
    """Writes ``ds`` in the foundation's dataset file format, with the label arrays added.

    The file is a ``pbjax.problems`` v1 ``.npz`` (:func:`pbjax.maps.io.save_problems`: maps,
    starts, goals and a JSON header whose metadata holds ``meta`` and ``movement`` under
    ``"pbjax.train"``),
    plus one extra ``.npy`` member per label array, so ``load_problems`` still reads it.
    Written to a temporary file and renamed, so a crash never leaves a half-written dataset.
    """
    from pbjax.maps.io import save_problems

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    extra = {k: v for k, v in ds.arrays.items() if k not in PROBLEM_KEYS}
    with atomic_path(path) as tmp:
        header = {"movement": ds.movement.to_dict(), **ds.meta, "arrays": sorted(extra)}
        save_problems(tmp, ds.problems(), metadata={"pbjax.train": header})
        with zipfile.ZipFile(tmp, "a", compression=zipfile.ZIP_DEFLATED) as z:
            for k, v in extra.items():
                with z.open(f"{k}.npy", "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, np.ascontiguousarray(v), allow_pickle=False)
    return path


def load_dataset(path) -> Dataset:
    """Reads a dataset written by :func:`save_dataset` (or a plain ``pbjax.problems`` file,
    which gives a dataset without labels; add them with :func:`augment`). Older files keep the
    movement model's fields at the top of the header; they are read too."""
    from pbjax.maps.io import load_problems

    path = Path(path)
    problems, metadata = load_problems(path)
    meta = dict(metadata.get("pbjax.train", {}))
    names = meta.pop("arrays", [])
    flat = {k: meta.pop(k) for k in ("connectivity", "corner_cutting", "unit_cost") if k in meta}
    movement = MovementModel.from_dict(meta.pop("movement", flat), where=f"{path}: movement").resolve(problems.ndim)
    meta.setdefault("tol", L.DEFAULT_TOL)
    meta.setdefault("max_len", 4 * max(problems.shape))
    meta.setdefault("view", 5)
    meta["families"], meta["map_names"] = list(problems.families), list(problems.map_names)
    arrays = {k: np.asarray(getattr(problems, k)) for k in PROBLEM_KEYS}
    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in names if k not in z.files]
        if missing:
            raise ValueError(f"{path}: label arrays {missing} named in the header are missing")
        arrays.update({k: z[k] for k in names})
    return Dataset(arrays, meta, movement)


def augment_file(path, fields: Sequence[str], **kw) -> Dataset:
    """Loads a saved dataset, adds ``fields`` (see :func:`augment`) and writes it back."""
    ds = augment(load_dataset(path), fields, **kw)
    save_dataset(path, ds)
    return ds


def split_indices(key: jax.Array, n: int, fractions=(0.6, 0.2, 0.2)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A seeded holdout split of ``n`` maps into train / validation / test indices.

    Args:
      key: PRNG key; the split is a function of it and ``n`` only.
      n: number of maps.
      fractions: three non-negative fractions summing to 1.

    Returns:
      three sorted, disjoint ``int64`` index arrays covering ``0 .. n-1``.
    """
    fr = np.asarray(fractions, np.float64)
    if fr.shape != (3,) or np.any(fr < 0) or abs(fr.sum() - 1.0) > 1e-6:
        raise ValueError(f"fractions: expected three non-negative numbers summing to 1, got {tuple(fractions)}")
    perm = np.asarray(jax.random.permutation(key, n))
    n_train = int(round(fr[0] * n))
    n_val = int(round(fr[1] * n))
    n_val = min(n_val, n - n_train)
    return np.sort(perm[:n_train]), np.sort(perm[n_train : n_train + n_val]), np.sort(perm[n_train + n_val :])


def batches(key: jax.Array | None, n: int, batch_size: int, *, drop_last: bool = True) -> Iterator[np.ndarray]:
    """Index batches over ``n`` items, shuffled by ``key`` (in order when ``key`` is None)."""
    if batch_size < 1:
        raise ValueError(f"batch_size: must be >= 1, got {batch_size}")
    order = np.arange(n) if key is None else np.asarray(jax.random.permutation(key, n))
    stop = (n // batch_size) * batch_size if drop_last else n
    for lo in range(0, stop, batch_size):
        yield order[lo : lo + batch_size]


def generate_dataset(key: jax.Array, *, families: Sequence[str], n_maps: int, shape, movement: MovementModel = MOVINGAI,
                     fields: Sequence[str] = ("labels",), **family_options) -> Dataset:
    """Generates ``n_maps`` maps per family with ``pbjax.maps.generate`` and labels them.

    Args:
      key: PRNG key; family ``i`` uses ``fold_in(key, i)``.
      families: generator family names (``pbjax.maps.generator_names()``).
      n_maps: maps per family.
      shape: map shape ``(H, W)``.
      movement: the movement model of the start/goal sampling (connectivity, corner cutting)
        and of the labels (also ``unit_cost``: moves cost 1 each, the GPPN paper's model).
      fields: label fields to compute.
      **family_options: passed to every ``generate`` call.
    """
    from pbjax import maps

    movement = as_movement(movement).resolve(len(shape))
    batches = [
        maps.generate(f, jax.random.fold_in(key, i), int(n_maps), shape=tuple(shape), movement=movement, **family_options)
        for i, f in enumerate(families)
    ]
    problems = batches[0] if len(batches) == 1 else maps.stack_problems(batches)
    return from_problems(problems, fields=fields, movement=movement)
