"""Datasets: labelling, augmentation of a saved file, the foundation's file format, splits."""

import jax
import numpy as np
import pytest
from train_oracle import dijkstra, random_maps

from pbjax import make_problems
from pbjax.maps.io import load_problems, save_problems
from pbjax.train import data as D


@pytest.fixture(scope="module")
def problems():
    occ, start, goal = random_maps(5, 6, (10, 10), fill=0.2)
    return make_problems(occ, start, goal, families=("uniform",))


def test_labels_then_augment_a_saved_file(problems, tmp_path):
    ds = D.from_problems(problems, fields=("labels",))
    assert ds.fields() == ["cost_to_go", "labels"]
    for i in range(len(ds)):
        ref = dijkstra(ds["occupancy"][i], ds["goal"][i], 8)
        fin = np.isfinite(ref)
        np.testing.assert_allclose(ds["cost_to_go"][i][fin], ref[fin], atol=1e-4)
    path = D.save_dataset(tmp_path / "ds.npz", ds)
    p2, meta = load_problems(path)  # still a plain pbjax.problems file
    np.testing.assert_array_equal(np.asarray(p2.occupancy), np.asarray(problems.occupancy))
    assert meta["pbjax.train"]["movement"] == {"connectivity": 8, "corner_cutting": False, "unit_cost": False}
    ds2 = D.augment_file(path, ["features"], view=3)
    assert ds2.fields() == list(D.FIELDS)
    back = D.load_dataset(path)
    assert back.fields() == list(D.FIELDS) and back.meta["view"] == 3 and back.movement == ds.movement
    np.testing.assert_array_equal(back["labels"], ds["labels"])  # kept, not recomputed
    assert back["feat_local_view"].shape == (6, 40, 3, 3)
    for k in back.arrays:
        np.testing.assert_array_equal(back[k], ds2[k])


def test_plain_problems_file_loads_as_unlabelled_dataset(problems, tmp_path):
    save_problems(tmp_path / "p.npz", problems)
    ds = D.load_dataset(tmp_path / "p.npz")
    assert ds.fields() == [] and len(ds) == 6 and ds.meta["families"] == ["uniform"]
    ds = D.augment(ds, ["labels"])
    assert ds["labels"].shape == (6, 10, 10, 8)


def test_augment_rejects_unknown_fields_and_settings(problems):
    ds = D.from_problems(problems, fields=())
    with pytest.raises(ValueError, match="fields: unknown field 'label'"):
        D.augment(ds, ["label"])
    with pytest.raises(ValueError, match="connectivity: not a label setting"):
        D.augment(ds, ["labels"], connectivity=4)


def test_split_is_seeded_disjoint_and_60_20_20():
    tr, va, te = D.split_indices(jax.random.key(0), 100)
    assert (len(tr), len(va), len(te)) == (60, 20, 20)
    assert sorted(np.concatenate([tr, va, te]).tolist()) == list(range(100))
    again = D.split_indices(jax.random.key(0), 100)
    assert all(np.array_equal(a, b) for a, b in zip((tr, va, te), again))
    assert not np.array_equal(tr, D.split_indices(jax.random.key(1), 100)[0])
    with pytest.raises(ValueError, match="fractions"):
        D.split_indices(jax.random.key(0), 10, (0.5, 0.2, 0.2))


def test_batches_cover_each_item_once():
    got = np.concatenate(list(D.batches(jax.random.key(3), 10, 3, drop_last=False)))
    assert sorted(got.tolist()) == list(range(10))
    assert [len(b) for b in D.batches(jax.random.key(3), 10, 3)] == [3, 3, 3]


def test_movement_model_is_typed_and_old_headers_still_load(problems, tmp_path):
    """A dataset holds its movement model as a value (concrete connectivity); a file written
    before that, with the model's fields at the top of its header, reads the same."""
    from pbjax.moves import MovementModel

    paper = MovementModel(corner_cutting=True, unit_cost=True)
    ds = D.from_problems(problems, fields=("cost_to_go",), movement=paper)
    assert ds.movement == MovementModel(8, True, True) and "unit_cost" not in ds.meta
    assert ds.take(np.arange(2)).movement == ds.movement
    d = np.asarray(ds["cost_to_go"])
    assert np.all(d[np.isfinite(d)] == np.round(d[np.isfinite(d)]))  # counts moves
    flat = {"connectivity": 8, "corner_cutting": True, "unit_cost": True, **ds.meta, "arrays": ["cost_to_go"]}
    save_problems(tmp_path / "old.npz", ds.problems(), metadata={"pbjax.train": flat})
    import zipfile

    with zipfile.ZipFile(tmp_path / "old.npz", "a") as z, z.open("cost_to_go.npy", "w") as f:
        np.lib.format.write_array(f, np.ascontiguousarray(ds["cost_to_go"]))
    old = D.load_dataset(tmp_path / "old.npz")
    assert old.movement == ds.movement and old.meta == ds.meta
    np.testing.assert_array_equal(old["cost_to_go"], ds["cost_to_go"])
    unlabelled = D.load_dataset(D.save_dataset(tmp_path / "plain.npz", D.from_problems(problems, fields=())))
    assert unlabelled.movement == MovementModel(8)


def test_family_id_outside_the_families_table_is_refused(problems, tmp_path):
    ds = D.from_problems(problems, fields=("cost_to_go",))
    bad = np.asarray(ds["family_id"]).copy()
    bad[4] = 1  # the table has one family, "uniform"
    with pytest.raises(ValueError, match=r"arrays\['family_id'\]: map 4 has family_id 1, outside meta\['families'\] \(1 names"):
        D.Dataset({**ds.arrays, "family_id": bad}, ds.meta, ds.movement)
    # a file written with such ids: the loader names the file and the field
    save_problems(tmp_path / "bad.npz", problems.replace(family_id=problems.family_id.at[4].set(1)))
    with pytest.raises(ValueError, match=r"bad\.npz: inconsistent problems: family_id: problem 4: 1 is not an index into the 1 names"):
        D.load_dataset(tmp_path / "bad.npz")
