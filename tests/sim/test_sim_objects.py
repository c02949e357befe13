"""Object splits by name (sim.objects.OBJECT_SPLITS): what recipes and command lines name instead of id ranges."""

from __future__ import annotations

import pytest

from sim.objects import (
    EVAL_IDS,
    OBJECT_SPLITS,
    TRAIN_IDS,
    VALIDATION_IDS,
    ReservedObjectError,
    check_training_objects,
    parse_objects,
    split_objects,
)


def test_the_splits_partition_the_trainable_ids_and_keep_the_held_out_apart():
    training, validation = set(OBJECT_SPLITS["training"]), set(OBJECT_SPLITS["validation"])
    assert training | validation == set(TRAIN_IDS) and not training & validation
    assert not set(OBJECT_SPLITS["held-out"]) & set(TRAIN_IDS)


def test_a_split_name_gives_its_objects_value():
    assert split_objects("validation") == f"{VALIDATION_IDS.start}-{VALIDATION_IDS.stop - 1}"
    assert parse_objects(split_objects("held-out")) == parse_objects("held-out")
    assert [int(r.key) for r in parse_objects("held-out")] == list(EVAL_IDS)
    with pytest.raises(ValueError, match="unknown object split 'test'"):
        split_objects("test")


def test_split_names_mix_with_ids_and_the_reserved_check_still_holds():
    refs = parse_objects("training,850")
    assert len(refs) == len(OBJECT_SPLITS["training"]) + 1
    check_training_objects(parse_objects("trainable"))
    with pytest.raises(ReservedObjectError):
        check_training_objects(parse_objects("held-out"))
