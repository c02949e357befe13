"""``robot.simulated.tool_frames``: tool scenes rendered in the cell and framed as the detector sees them."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("pybullet") is None, reason="pybullet (sim extra) not installed"
)


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    from robot.simulated.tool_frames import write_cell_frames

    return write_cell_frames(tmp_path_factory.mktemp("cell-frames"), "train", 3, progress=False)


def test_frames_are_the_cell_camera_at_the_detectors_scale(frames):
    from grasp.data.tool_scenes import ToolDataset
    from grasp.objdet_post import PAD_VALUE
    from sim.tool_scenes import TOOL_IMAGE_SIZE

    manifest = json.loads((frames / "manifest.json").read_text())["config"]
    scale = manifest["detector_scale"]
    assert 0.2 < scale < 0.5  # the 640x480 cell frame shrinks to well inside the 256 input
    ds = ToolDataset(frames)
    assert len(ds) == 3
    boxes = 0
    for i in range(len(ds)):
        s = ds[i]
        assert s.image.shape == (TOOL_IMAGE_SIZE, TOOL_IMAGE_SIZE, 3)
        assert (s.image[0, 0] == PAD_VALUE).all() and (s.image[-1, -1] == PAD_VALUE).all()  # padded grey
        for rec, box in zip(ds.labels(i)["objects"], s.boxes, strict=True):
            frame_box = np.array(rec["frame_box"])
            np.testing.assert_allclose(box[2:] - box[:2], (frame_box[2:] - frame_box[:2]) * scale, atol=1e-3)
            x0, y0, x1, y1 = box.astype(int)
            patch = s.image[y0:y1, x0:x1].astype(float)
            assert patch.std() > 5  # the tool stands out from the table inside its box
            boxes += 1
    assert boxes >= 1


def test_the_validation_and_figure_scenes_stay_out_of_datasets(tmp_path):
    from robot.simulated.tool_frames import write_cell_frames
    from sim.defaults import VALIDATION_TOOL_SCENE_START

    with pytest.raises(ValueError, match="stops before them"):
        write_cell_frames(tmp_path, "heldout", 10, start=VALIDATION_TOOL_SCENE_START - 5, progress=False)


def test_shifted_scenes_keep_the_tools_cut_by_the_frames_edge(tmp_path):
    from grasp.data.tool_scenes import ToolDataset
    from robot.simulated.tool_frames import write_cell_frames

    root = write_cell_frames(tmp_path, "train", 6, start=4000, progress=False, edge_shift_m=0.12)
    assert json.loads((root / "manifest.json").read_text())["config"]["edge_shift_m"] == 0.12
    ds = ToolDataset(root)
    frame_boxes = [np.array(o["frame_box"]) for i in range(len(ds)) for o in ds.labels(i)["objects"]]
    cut = [b for b in frame_boxes if b[0] <= 0 or b[1] <= 0 or b[2] >= 640 or b[3] >= 480]
    assert cut, "no tool reaches the frame's edge"
    unshifted = write_cell_frames(tmp_path / "plain", "train", 6, start=4000, progress=False)
    plain = ToolDataset(unshifted)
    assert [np.array(o["frame_box"]) for i in range(len(plain)) for o in plain.labels(i)["objects"]
            if o["frame_box"][0] <= 0 or o["frame_box"][2] >= 640] == []
