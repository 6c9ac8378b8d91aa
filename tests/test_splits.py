"""Tests of replication.data.splits."""

from __future__ import annotations

import json

import pytest

from replication.data.splits import (
    Split,
    auto_sizes,
    check_split_config,
    largest_remainder,
    load_split,
    make_split,
    protocol_split,
)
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
        ({"n_train": 350, "n_test": 100}, "is more than the 400 stems to draw from"),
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


# --- the protocols on a data set: sizes that fit, split files checked against their sets ---


@pytest.fixture(scope="module")
def sets(tmp_path_factory):
    """9 Train400 pairs (one truncated image) and 3 Test134 pairs, in the archive folders."""
    from tests.make3d_fixtures import truncate, write_pair

    root = tmp_path_factory.mktemp("sets")
    train = [f"t{i}-p-1t0" for i in range(9)]
    test = [f"x{i}-p-2t0" for i in range(3)]
    for i, s in enumerate(train):
        write_pair(root, s, image_dir="Train400Img", depth_dir="Train400Depth", seed=i)
    for i, s in enumerate(test):
        write_pair(root, s, image_dir="Test134", depth_dir="Gridlaserdata", seed=20 + i)
    truncate(root / "Train400Img" / f"img-{train[0]}.jpg")
    return root, train, test


def _open(root):
    from replication.data.make3d import open_dataset

    return open_dataset(root, on_bad="skip")


def _random(**kw):
    return {"protocol": "random", "seed": 0, "n_train": "auto", "n_test": "auto", **kw}


@pytest.mark.parametrize(
    ("usable", "expected"),
    [
        (400, (300, 100, "papers")),
        (399, (299, 100, "three_to_one")),
        (534, (400, 134, "three_to_one")),
        (8, (6, 2, "three_to_one")),
        (4, (3, 1, "three_to_one")),
    ],
)
def test_auto_sizes(usable, expected):
    assert auto_sizes(usable) == expected
    assert sum(expected[:2]) == usable


def test_auto_sizes_refuses_below_the_minimum():
    with pytest.raises(ConfigError, match="at least 4 pairs"):
        auto_sizes(3)


@pytest.mark.parametrize(
    ("sp", "message"),
    [
        (_random(n_train=300), r"split.n_train=300 with split.n_test=auto: give both"),
        (_random(n_test=0), r"split.n_test=0: must be auto or a positive integer"),
        (_random(n_train="many"), r"split.n_train='many': must be auto"),
        (_random(n_train=True, n_test=3), r"split.n_train=True"),
        ({"protocol": "train400_test134", "n_train": 5}, r"split.n_train cannot be set"),
    ],
)
def test_check_split_config_sizes(sp, message):
    with pytest.raises(ConfigError, match=message):
        check_split_config(sp)


def test_check_split_config_accepts_auto_and_integers():
    check_split_config(_random())
    check_split_config(_random(n_train=6, n_test=2))
    check_split_config({"protocol": "train400_test134", "seed": None})


def test_validate_config_accepts_the_auto_default(tmp_path):
    from replication.config import compose_plain, validate_config

    cfg = compose_plain(["dataset=make3d", f"dataset.root={tmp_path}"])
    assert (cfg["split"]["n_train"], cfg["split"]["n_test"]) == ("auto", "auto")
    validate_config(cfg)
    cfg["split"]["n_train"] = 7
    with pytest.raises(ConfigError, match="give both sizes as integers"):
        validate_config(cfg)


def test_auto_sizes_fit_the_usable_train400_pairs(sets):
    """The defect: with one bad Train400 file skipped, the fixed 300/100 did not fit; auto
    takes 3:1 of the usable Train400 pairs and says so in the split record."""
    root, train, test = sets
    split = protocol_split(_open(root), _random())
    assert (len(split.train), len(split.test)) == (6, 2)
    assert not (set(split.train) | set(split.test)) & {*test, train[0]}
    assert split.sizes_rule == "three_to_one"
    assert "6/2 of 8 usable Train400 pairs (1 skipped as bad; the 3 Test134 pairs are never " \
        "drawn by split=random)" in split.sizes_note  # fmt: skip
    record = split.to_dict()
    assert record["sizes_rule"] == "three_to_one" and record["sizes_note"] == split.sizes_note
    assert Split.from_dict(record) == split


def test_explicit_sizes_are_taken_exactly_or_refused_counting_the_right_stems(sets):
    root, _, _ = sets
    ds = _open(root)
    split = protocol_split(ds, _random(n_train=5, n_test=3))
    assert (len(split.train), len(split.test), split.sizes_rule) == (5, 3, "explicit")
    with pytest.raises(ConfigError) as info:
        protocol_split(ds, _random(n_train=7, n_test=2))
    message = str(info.value)
    assert "split.n_train + split.n_test = 7 + 2 = 9 is more than the 8 usable Train400 pairs" in (
        message
    )
    assert "(1 skipped as bad; the 3 Test134 pairs are never drawn by split=random)" in message
    assert "split.n_train=auto split.n_test=auto takes 6/2" in message


def test_a_test134_only_folder_says_what_it_has(sets, tmp_path):
    """The defect: "more than the 0 stems of the data set" while verify reported 3 (here)
    valid pairs: the message now counts the Test134 pairs random never draws."""
    import shutil

    root, _, _ = sets
    for d in ("Test134", "Gridlaserdata"):
        shutil.copytree(root / d, tmp_path / d)
    with pytest.raises(ConfigError) as info:
        protocol_split(_open(tmp_path), _random())
    message = str(info.value)
    assert "split=random needs at least 4 usable Train400 pairs (3 to train, 1 to test)" in message
    assert "0 usable Train400 pairs (0 skipped as bad; the 3 Test134 pairs are never drawn" in (
        message
    )


def test_a_split_file_naming_test134_stems_is_refused_under_random(sets, tmp_path):
    """The defect: a split file putting Test134 stems in test was taken with split=random."""
    root, train, test = sets
    path = Split(tuple(train[1:5]), tuple(test), None, "hand").to_json(tmp_path / "s.json")
    with pytest.raises(ConfigError) as info:
        protocol_split(_open(root), _random(file=str(path)))
    message = str(info.value)
    assert f"{path}: split=random draws from Train400 only" in message
    assert f"3 Test134 stems in test: {', '.join(test)}" in message
    path = Split((test[0], *train[1:4]), tuple(train[4:6]), None, "hand").to_json(path)
    with pytest.raises(ConfigError, match=f"1 Test134 stem in train: {test[0]}"):
        protocol_split(_open(root), _random(file=str(path)))


def test_a_split_file_of_train400_stems_is_taken_with_its_skipped_stems_left_out(sets, tmp_path):
    root, train, _ = sets
    path = Split(tuple(train[:5]), tuple(train[5:7]), 3, "hand").to_json(tmp_path / "s.json")
    split = protocol_split(_open(root), _random(seed=3, file=str(path)))
    assert split.train == tuple(train[1:5]) and split.test == tuple(train[5:7])
    assert [s for s, _ in split.left_out] == [train[0]] and split.sizes_rule == "file"
    assert (
        protocol_split(_open(root), _random(seed=3, file=str(path), n_train=5, n_test=2)) == split
    )
    with pytest.raises(ConfigError, match=r"split\.n_train=4, but the split file lists 5 train"):
        protocol_split(_open(root), _random(seed=3, file=str(path), n_train=4, n_test=2))


def test_train400_test134_records_its_rule(sets):
    root, train, test = sets
    split = protocol_split(_open(root), {"protocol": "train400_test134", "seed": None})
    assert split.train == tuple(train[1:]) and split.test == tuple(test)
    assert split.sizes_rule == "every_usable_pair"


# --- a Test134-list stem found in the Train400 folders is never trained on ---------------

LEAK = "op2-p-015t000"  # on the shipped Test134 list


@pytest.fixture(scope="module")
def leaked(tmp_path_factory):
    """8 Train400 pairs, the Test134-list stem LEAK copied into the Train400 folders, and 2
    Test134 pairs in their own folders."""
    from replication.data.make3d import test134_stems
    from tests.make3d_fixtures import write_pair

    root = tmp_path_factory.mktemp("leaked")
    train = [f"t{i}-p-1t0" for i in range(8)]
    test = ["op1-p-282t000", "060705-17.10.14-p-049t000"]
    assert LEAK in test134_stems() and set(test) <= test134_stems()
    for i, s in enumerate([*train, LEAK]):
        write_pair(root, s, image_dir="Train400Img", depth_dir="Train400Depth", seed=i)
    for i, s in enumerate(test):
        write_pair(root, s, image_dir="Test134", depth_dir="Gridlaserdata", seed=20 + i)
    return root, train, test


def test_train400_test134_never_trains_on_a_test134_list_stem(leaked):
    """The defect: the stem was trained on and the test count dropped to 133 unnoticed."""
    root, train, test = leaked
    ds = _open(root)
    assert [w.stem for w in ds.warnings] == [LEAK]
    split = protocol_split(ds, {"protocol": "train400_test134", "seed": None})
    assert split.train == tuple(train) and split.test == tuple(sorted(test))
    left = dict(split.left_out)
    assert "on Make3D's Test134 list" in left[LEAK] and "Train400 folders" in left[LEAK]
    assert len(split.test) + len(split.left_out) == 134  # metrics.json's test_expected


@pytest.mark.parametrize("seed", range(6))
def test_random_never_draws_a_test134_list_stem(leaked, seed):
    root, train, _ = leaked
    split = protocol_split(_open(root), _random(seed=seed))
    assert LEAK not in split.train and LEAK not in split.test
    assert set(split.train) | set(split.test) == set(train)  # 6/2: 3:1 of the 8 it may use
    assert [s for s, _ in split.left_out] == [LEAK]
    assert "1 Test134-list stem in the Train400 folders never used" in split.sizes_note


def test_a_split_file_naming_a_test134_list_stem_leaves_it_out(leaked, tmp_path):
    root, train, _ = leaked
    path = Split((LEAK, *train[:4]), tuple(train[4:6]), 0, "hand").to_json(tmp_path / "s.json")
    split = protocol_split(_open(root), _random(file=str(path)))
    assert split.train == tuple(train[:4]) and split.test == tuple(train[4:6])
    assert [s for s, _ in split.left_out] == [LEAK]


# --- split.seed and split.stratify against a split file's own record ----------------------


@pytest.fixture(scope="module")
def labelled(sets, tmp_path_factory):
    """The ``sets`` folder with two environments among its usable Train400 pairs."""
    from replication.data.make3d import open_dataset

    root, train, test = sets
    labels = {s: ("forest", "campus")[i % 2] for i, s in enumerate([*train, *test])}
    return open_dataset(root, on_bad="skip", categories=labels)


def test_a_split_file_takes_only_its_own_seed(labelled, tmp_path):
    """The defect: split.seed was ignored with split.file; seeds 0 and 3 gave folders seed0_...
    and seed3_... with one split, and metrics.json recorded the file's seed."""
    drawn = protocol_split(labelled, _random(seed=0))
    assert drawn.source == "stratified"
    path = drawn.to_json(tmp_path / "split.json")
    split = protocol_split(labelled, _random(seed=0, file=str(path)))
    assert (split.train, split.test, split.seed) == (drawn.train, drawn.test, 0)
    with pytest.raises(ConfigError) as info:
        protocol_split(labelled, _random(seed=3, file=str(path)))
    message = str(info.value)
    assert f"{path}: the split file records seed 0, but split.seed=3" in message
    assert message.endswith("set split.seed=0")
    with pytest.raises(
        ConfigError, match=r"drawn stratified by environment .*split.stratify=false"
    ):
        protocol_split(labelled, _random(seed=0, stratify=False, file=str(path)))
    # a run that read the file writes a split.json of source file:<path>: its seed still holds
    again = split.to_json(tmp_path / "again.json")
    with pytest.raises(ConfigError, match=r"records seed 0, but split\.seed=1"):
        protocol_split(labelled, _random(seed=1, file=str(again)))
    assert protocol_split(labelled, _random(seed=0, stratify=False, file=str(again))).seed == 0


def test_a_plain_split_file_refuses_stratify_where_it_would_stratify(labelled, sets, tmp_path):
    drawn = protocol_split(labelled, _random(seed=2, stratify=False))
    assert drawn.source == "random"
    path = drawn.to_json(tmp_path / "split.json")
    assert protocol_split(labelled, _random(seed=2, stratify=False, file=str(path))).seed == 2
    with pytest.raises(ConfigError, match=r"without stratification .*2 environments.*=false$"):
        protocol_split(labelled, _random(seed=2, stratify=True, file=str(path)))
    # without labels, stratify=true draws the same plain split: both are consistent
    assert protocol_split(_open(sets[0]), _random(seed=2, stratify=True, file=str(path))).seed == 2


def test_a_split_file_without_a_seed_takes_any_seed(labelled, sets, tmp_path):
    """Nothing to contradict: the run records the file's null seed ("no seed" in the report)."""
    _, train, _ = sets
    path = Split(tuple(train[1:5]), tuple(train[5:7]), None, "hand").to_json(tmp_path / "s.json")
    for seed, stratify in ((0, True), (3, False)):
        split = protocol_split(labelled, _random(seed=seed, stratify=stratify, file=str(path)))
        assert split.seed is None and split.train == tuple(train[1:5])
