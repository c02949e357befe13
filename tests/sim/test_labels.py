"""sim.labels: candidates, physics labels, and Cornell-format files read back by grasp.data.CornellDataset."""

from __future__ import annotations

import numpy as np
import pytest

from grasp.data import CornellDataset
from grasp.geometry import angle_diff
from sim.labels import (
    SIM_ID_OFFSET,
    antipodal_candidates,
    label_scene,
    model_candidates,
    random_candidates,
    sample_stem,
    write_cornell,
)
from sim.objects import parse_objects
from sim.scene import make_scene

N_ANTIPODAL = 4
N_RANDOM = 2


@pytest.fixture(scope="module")
def labelled(world):
    spec = make_scene(world, 5, parse_objects("0-899"), 2)
    return label_scene(world, spec, np.random.default_rng(0), N_ANTIPODAL, N_RANDOM)


def test_candidates_are_executed_and_split(labelled):
    kinds = [c.kind for c in labelled.candidates]
    assert kinds.count("random") == N_RANDOM * len(labelled.spec.objects)
    assert 0 < kinds.count("antipodal") <= N_ANTIPODAL * len(labelled.spec.objects)
    assert len(labelled.results) == len(labelled.candidates)
    assert len(labelled.positives) + len(labelled.negatives) == len(labelled.candidates)
    for c, r in zip(labelled.candidates, labelled.results, strict=True):
        assert r.target == c.target
        assert r.success == (r.reason == "success")
    # antipodal candidates are better grasps than random ones
    rate = {
        k: np.mean(
            [r.success for c, r in zip(labelled.candidates, labelled.results, strict=True) if c.kind == k]
        )
        for k in ("antipodal", "random")
    }
    assert rate["antipodal"] >= rate["random"]
    assert rate["antipodal"] > 0


def test_model_candidates_target_the_object_under_their_centre(labelled):
    obs = labelled.observation
    index = obs.visible_objects()[0]
    ys, xs = np.nonzero(obs.object_mask(index))
    by, bx = np.argwhere(obs.mask == 0)[0]
    rects = np.array([[xs[0] + 0.5, ys[0] + 0.5, 39.0, 11.0, 0.3], [bx + 0.5, by + 0.5, 26.0, 11.0, -0.2]])
    on, off = model_candidates(obs, rects, opening_scale=1.3, jaw_px=18.0)
    assert (on.target, off.target) == (index, None) and on.kind == off.kind == "model"
    np.testing.assert_allclose(on.rect, [xs[0] + 0.5, ys[0] + 0.5, 39.0, 18.0, 0.3])  # executed as proposed
    np.testing.assert_allclose(on.label, [xs[0] + 0.5, ys[0] + 0.5, 30.0, 18.0, 0.3])  # labelled at the net's width


def test_label_scene_executes_proposed_candidates_last(world, labelled):
    """A proposer's candidates come after the per-object ones, which keep their random draws."""
    proposed = []

    def propose(obs):
        proposed.append(model_candidates(obs, labelled.candidates[0].rect[None], opening_scale=2.0))
        return proposed[-1]

    again = label_scene(world, labelled.spec, np.random.default_rng(0), N_ANTIPODAL, N_RANDOM, propose=propose)
    n = len(labelled.candidates)
    assert [c.rect.tolist() for c in again.candidates[:n]] == [c.rect.tolist() for c in labelled.candidates]
    assert again.candidates[n:] == proposed[0] and len(again.results) == n + 1
    labels = again.positives if again.results[-1].success else again.negatives
    assert np.isclose(labels[:, 2], labelled.candidates[0].rect[2] / 2).any()


def test_candidates_lie_on_their_object(labelled):
    obs = labelled.observation
    rng = np.random.default_rng(1)
    for index in obs.visible_objects():
        mask = obs.object_mask(index)
        for c in antipodal_candidates(obs, index, 5, rng) + random_candidates(obs, index, 5, rng):
            x, y = int(c.rect[0]), int(c.rect[1])
            # random centres are on the mask; antipodal centres are between two boundary points of it
            near = mask[max(y - 3, 0) : y + 4, max(x - 3, 0) : x + 4]
            assert near.any() or c.kind == "antipodal"
            assert c.target == index and c.rect[2] > 0


def test_label_files_round_trip_through_cornell_loader(labelled, tmp_path):
    obs = labelled.observation
    stem = sample_stem(3)
    write_cornell(tmp_path, stem, obs.rgb, obs.depth, labelled.positives, labelled.negatives)
    ds = CornellDataset(tmp_path)
    assert len(ds) == 1
    sample = ds[0]
    assert sample.sample_id == stem and sample.group_id == SIM_ID_OFFSET + 3
    np.testing.assert_array_equal(sample.image, obs.rgb)  # PNG is lossless
    np.testing.assert_array_equal(sample.depth, obs.depth)  # float32 TIFF
    for got, want in ((sample.positives, labelled.positives), (sample.negatives, labelled.negatives)):
        assert got.shape == want.shape
        np.testing.assert_allclose(got[:, :4], want[:, :4], atol=2e-3)  # 3 decimals in the files
        assert np.all(angle_diff(got[:, 4], want[:, 4]) < 1e-3)


def test_empty_negatives_file_reads_back(tmp_path):
    rgb = np.zeros((8, 8, 3), np.uint8)
    depth = np.ones((8, 8), np.float32)
    rect = np.array([[4.0, 4.0, 4.0, 2.0, 0.3]])
    write_cornell(tmp_path, sample_stem(0), rgb, depth, rect, np.zeros((0, 5)))
    sample = CornellDataset(tmp_path)[0]
    assert sample.negatives.shape == (0, 5) and sample.positives.shape == (1, 5)
