"""``sim.cell.tool_frames``: tool scenes rendered in the cell and framed as the detector sees them."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

FRAME_W, FRAME_H = 640, 480  # the cell camera's frame (robot/configs/sim_fixed_camera.yaml)

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("pybullet") is None, reason="pybullet (sim extra) not installed"
)


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    from sim.cell.tool_frames import write_cell_frames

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
    from sim.cell.tool_frames import write_cell_frames
    from sim.defaults import VALIDATION_TOOL_SCENE_START

    with pytest.raises(ValueError, match="stops before them"):
        write_cell_frames(tmp_path, "heldout", 10, start=VALIDATION_TOOL_SCENE_START - 5, progress=False)


def test_shifted_scenes_keep_the_tools_cut_by_the_frames_edge(tmp_path):
    from grasp.data.tool_scenes import ToolDataset
    from sim.cell.tool_frames import write_cell_frames

    def cut_fraction(root) -> float:
        ds = ToolDataset(root)
        boxes = [o["frame_box"] for i in range(len(ds)) for o in ds.labels(i)["objects"]]
        return sum(min(b[0], b[1]) <= 0 or b[2] >= FRAME_W or b[3] >= FRAME_H for b in boxes) / len(boxes)

    root = write_cell_frames(tmp_path / "shifted", "train", 6, start=4000, progress=False, edge_shift_m=0.12)
    assert json.loads((root / "manifest.json").read_text())["config"]["edge_shift_m"] == 0.12
    # unshifted, a tool reaches the edge only when it moves while the scene settles again (2 % of 872 boxes)
    plain = cut_fraction(write_cell_frames(tmp_path / "plain", "train", 6, start=4000, progress=False))
    assert cut_fraction(root) >= 0.3 and plain < 0.2
    with pytest.raises(ValueError, match="edge_shift_m"):
        write_cell_frames(tmp_path / "bad", "train", 1, progress=False, edge_shift_m=-0.1)
