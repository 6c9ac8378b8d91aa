"""Tests of replication.data.splits."""

from __future__ import annotations

import json

import pytest

from replication.data.splits import Split, largest_remainder, load_split, make_split
from replication.errors import ConfigError

STEMS = [f"s{i:03d}" for i in range(400)]
FOUR = {s: ("forest", "campus", "forest_campus", "indoor")[i % 4] for i, s in enumerate(STEMS)}


def test_make_split_smoke_sizes_sorted_disjoint():
    split = make_split(STEMS, None)
    assert isinstance(split, Split)
    assert len(split.train) == 300 and len(split.test) == 100
    assert list(split.train) == sorted(split.train) and list(split.test) == sorted(split.test)
    assert not set(split.train) & set(split.test)
    assert split.seed == 0 and split.source == "random"


def test_make_split_deterministic_and_seed_dependent():
    a = make_split(reversed(STEMS), FOUR, seed=3)
    b = make_split(STEMS, FOUR, seed=3)  # the input order does not matter
    assert a == b
    assert make_split(STEMS, FOUR, seed=4) != a


def test_make_split_stratified_equal_categories():
    split = make_split(STEMS, FOUR, n_train=300, n_test=100)
    assert split.source == "stratified"
    for env in set(FOUR.values()):
        assert sum(FOUR[s] == env for s in split.train) == 75
        assert sum(FOUR[s] == env for s in split.test) == 25


def test_make_split_uneven_by_hand():
    # sizes a 5, b 3, c 2; take 6 + 3 = 9. Quotas 4.5/2.7/1.8 -> floors 4/2/1, the two spare
    # units to c (.8) and b (.7): a 4, b 3, c 2. Train 6 of those: 2.67/2/1.33 -> 2/2/1, the
    # spare unit to a: train a 3, b 2, c 1; test a 1, b 1, c 1.
    cats = {f"a{i}": "a" for i in range(5)} | {f"b{i}": "b" for i in range(3)}
    cats |= {f"c{i}": "c" for i in range(2)}
    split = make_split(cats, cats, n_train=6, n_test=3, seed=1)
    count = {
        name: [sum(cats[s] == name for s in part) for part in (split.train, split.test)]
        for name in "abc"
    }
    assert count == {"a": [3, 1], "b": [2, 1], "c": [1, 1]}


def test_largest_remainder_exact_totals():
    assert largest_remainder(9, {"a": 5, "b": 3, "c": 2}) == {"a": 4, "b": 3, "c": 2}
    assert largest_remainder(2, {"x": 1, "y": 1, "z": 1}) == {"x": 1, "y": 1, "z": 0}
    assert largest_remainder(0, {"x": 0}) == {"x": 0}


def test_make_split_whole_data_set():
    split = make_split(STEMS[:10], None, n_train=7, n_test=3)
    assert set(split.train) | set(split.test) == set(STEMS[:10])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_train": 350, "n_test": 100}, "is more than the 400 stems"),
        ({"n_train": 0}, "n_train must be an integer >= 1"),
        ({"n_test": -1}, "n_test must be an integer >= 0"),
        ({"seed": 1.5}, "seed must be an integer"),
    ],
)
def test_make_split_errors(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        make_split(STEMS, None, **kwargs)


def test_make_split_stem_without_category():
    with pytest.raises(ConfigError, match="stems without a category: s399"):
        make_split(STEMS, {s: "x" for s in STEMS[:-1]})


def test_split_rejects_overlap():
    with pytest.raises(ConfigError, match="share stems: b"):
        Split(("a", "b"), ("b",), None, "test")


def test_to_json_and_load_split_round_trip(tmp_path):
    split = make_split(STEMS, FOUR, seed=7)
    path = split.to_json(tmp_path / "runs" / "split.json")
    assert json.loads(path.read_text())["seed"] == 7
    loaded = load_split(path, stems=STEMS)
    assert (loaded.train, loaded.test, loaded.seed) == (split.train, split.test, 7)
    assert loaded.source == f"file:{path}"
    assert Split.from_dict(split.to_dict()) == split


def test_load_split_unknown_stems(tmp_path):
    path = Split(("a", "zz"), ("b",), None, "hand").to_json(tmp_path / "s.json")
    with pytest.raises(
        ConfigError, match=r"s\.json: the split names 1 stem\(s\) not in the data set: zz"
    ):
        load_split(path, stems=["a", "b"])


def test_load_split_malformed(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_split(tmp_path / "none.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ConfigError, match="cannot read the split file"):
        load_split(bad)
    bad.write_text(json.dumps({"train": "abc", "test": []}))
    with pytest.raises(ConfigError, match="'train' must be a list"):
        load_split(bad)
