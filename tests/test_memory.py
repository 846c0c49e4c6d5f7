import json
import shutil

import numpy as np
import pytest

from ktrl.memory import StoreError, read_memory, write_memory
from ktrl.play import Transitions

ATTRS = {"role": "target", "env": {"game": "pong"}, "transform": "rot90", "policy": "uniform_random",
         "epsilon": 1.0, "seed": 0, "n_actions": 6, "state_format": "frames"}


def _data(n=30, seed=0):
    rng = np.random.default_rng(seed)
    obs = rng.integers(0, 256, (n, 4, 84, 84), dtype=np.uint8)
    return Transitions(obs, rng.integers(0, 6, n), rng.random(n, dtype=np.float32),
                       np.roll(obs, 1, axis=0), rng.random(n) < 0.1, np.zeros(n, bool))


@pytest.fixture
def store(tmp_path):
    path = tmp_path / "m.zarr"
    write_memory(path, _data(), ATTRS, chunk_transitions=10)
    return path


def test_round_trip(store):
    data, attrs = read_memory(store, expect={"transform": "rot90"})
    for name, arr in _data()._asdict().items():
        np.testing.assert_array_equal(getattr(data, name), arr)
        assert getattr(data, name).dtype == arr.dtype
    assert attrs["policy"] == "uniform_random" and attrs["format"] == "ktrl.memory/1"
    assert "package_version" in attrs


def test_few_large_chunks(store):
    chunks = [p for p in (store / "obs").rglob("*") if p.is_file() and p.name != "zarr.json"]
    assert len(chunks) == 3  # 30 transitions in chunks of 10


def test_overwrite_is_atomic_and_leaves_no_temporaries(store):
    write_memory(store, _data(seed=1), ATTRS, chunk_transitions=10)
    np.testing.assert_array_equal(read_memory(store)[0].action, _data(seed=1).action)
    assert [p.name for p in store.parent.iterdir()] == ["m.zarr"]


def test_failed_write_leaves_old_store(store):
    bad = _data()._replace(action=np.zeros(3, np.int64))
    with pytest.raises(ValueError, match=r"expected uint8 \(3, 4, 84, 84\)"):
        write_memory(store, bad, ATTRS, 10)
    assert len(read_memory(store)[0].action) == 30
    assert [p.name for p in store.parent.iterdir()] == ["m.zarr"]


def _edit_meta(path, fn):
    meta = json.loads(path.read_text())
    fn(meta)
    path.write_text(json.dumps(meta))


@pytest.mark.parametrize(("damage", "message"), [
    (lambda s: shutil.rmtree(s), "memory store not found"),
    (lambda s: (s / "zarr.json").unlink(), "not a zarr group"),
    (lambda s: shutil.rmtree(s / "reward"), "array 'reward' missing"),
    (lambda s: _edit_meta(s / "zarr.json", lambda m: m["attributes"].pop("policy")),
     "attribute 'policy' missing"),
    (lambda s: _edit_meta(s / "zarr.json", lambda m: m["attributes"].update(format="x")),
     "attribute 'format' is 'x'"),
    (lambda s: _edit_meta(s / "action" / "zarr.json", lambda m: m.update(data_type="float32")),
     "array 'action' has dtype float32, expected int64"),
    (lambda s: _edit_meta(s / "terminated" / "zarr.json", lambda m: m.update(shape=[31])),
     "array 'terminated' has 31 rows"),
    (lambda s: _edit_meta(s / "obs" / "zarr.json", lambda m: m.update(
        shape=[30, 4, 84], chunk_grid={"name": "regular", "configuration": {"chunk_shape": [10, 4, 84]}})),
     "array 'obs' has shape"),
    (lambda s: (s / "obs" / "c" / "1" / "0" / "0" / "0").unlink(), "array 'obs' has 1 of 3 chunks missing"),
    (lambda s: (s / "next_obs" / "c" / "2" / "0" / "0" / "0").write_bytes(b"garbage"),
     "array 'next_obs' cannot be read"),
])
def test_each_damage_is_named(store, damage, message):
    damage(store)
    with pytest.raises(StoreError, match=message):
        read_memory(store)


def test_expected_attributes_are_checked(store):
    with pytest.raises(StoreError, match="attribute 'transform' is 'rot90', expected 'identity'"):
        read_memory(store, expect={"transform": "identity"})
