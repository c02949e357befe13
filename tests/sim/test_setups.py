"""sim.setups: setup families drawn as stated, framed by their calibration, the held-out family kept out of data."""

from __future__ import annotations

import json
from dataclasses import replace

import cv2
import numpy as np
import pytest

from grasp.framing import scale_for
from sim.camera import NOMINAL_METRES_PER_PIXEL
from sim.generate import GenerateConfig, jaw_for, net_view
from sim.labels import LABEL_JAW_PX
from sim.objects import parse_objects
from sim.planners import OnnxModel
from sim.randomise import DrawOptions, draw_scene
from sim.scene import make_scene
from sim.setups import HELDOUT_SETUPS, SETUPS, TRAINING_SETUPS, draw_tilt, setup_named

REFS = parse_objects("0-899")


def _draw(setup: str | None, seed: int, n: int = 3):
    return draw_scene(np.random.default_rng(seed), REFS, n, "randomised", True, 224, seed, DrawOptions(setup=setup))


def _tilt_deg(spec) -> float:
    up = -spec.camera.camera().rotation[:, 2]
    return float(np.degrees(np.arccos(up[2])))


@pytest.mark.parametrize("name", sorted(SETUPS))
def test_a_family_draws_within_its_ranges(name):
    s = SETUPS[name]
    specs = [_draw(name, seed) for seed in range(40)]
    cams = [p.camera for p in specs]
    assert all(s.camera_height[0] <= c.distance <= s.camera_height[1] for c in cams)
    assert all(s.fov_deg[0] <= c.fov_deg <= s.fov_deg[1] for c in cams)
    assert {c.width for c in cams} == set(s.image_sizes) and all(c.width == c.height for c in cams)
    tilts = [_tilt_deg(p) for p in specs]
    assert s.tilt_deg[0] - 1e-6 <= min(tilts) and max(tilts) <= s.tilt_deg[1] + 1e-6
    frictions = [o.friction for p in specs for o in p.objects]
    assert s.friction[0] <= min(frictions) and max(frictions) <= s.friction[1]
    for c in cams:  # the calibration misses the truth by at most the family's error
        truth = c.camera().metres_per_pixel(0.0)
        assert 1 / (1 + s.calibration_error) - 1e-9 <= c.calibration / truth <= 1 + s.calibration_error + 1e-9
    ratios = [c.calibration / c.camera().metres_per_pixel(0.0) for c in cams]
    assert np.ptp(ratios) > s.calibration_error / 2  # drawn, not fixed


def test_the_tilt_points_any_way():
    rng = np.random.default_rng(0)
    family = replace(setup_named("wide"), tilt_deg=(20.0, 20.0))
    axes = np.array([draw_tilt(rng, family) for _ in range(200)])
    assert np.all(np.abs(axes) <= np.deg2rad(20.0) + 1e-9)
    assert (axes[:, 0] > 0.1).any() and (axes[:, 0] < -0.1).any() and (axes[:, 1] > 0.1).any()


def test_the_nominal_draw_has_no_calibration_and_round_trips_one():
    assert _draw(None, 3).camera.calibration is None
    spec = _draw("wide", 3)
    assert type(spec).from_json(spec.to_json()).camera.calibration == spec.camera.calibration


def test_the_families_are_told_apart():
    assert set(TRAINING_SETUPS).isdisjoint(HELDOUT_SETUPS) and set(TRAINING_SETUPS) | set(HELDOUT_SETUPS) == set(SETUPS)
    held, wide = setup_named("high-tilt"), setup_named("wide")
    assert held.tilt_deg[1] > wide.tilt_deg[1] and held.camera_height[1] > wide.camera_height[1]
    with pytest.raises(ValueError, match="unknown setup 'lab'"):
        setup_named("lab")


@pytest.mark.parametrize(
    ("options", "randomise", "message"),
    [
        (DrawOptions(setup="wide", object_scale=(2.0, 2.0)), True, "leave --object-scale"),
        (DrawOptions(setup="wide", camera_height=(0.3, 0.4)), True, "leave --object-scale"),
        (DrawOptions(setup="wide"), False, "randomised"),
        (DrawOptions(setup="lab"), True, "unknown setup"),
    ],
)
def test_bad_setup_options_are_named(options, randomise, message):
    with pytest.raises(ValueError, match=message):
        options.validate(randomise)


def test_training_data_refuses_the_held_out_family():
    with pytest.raises(ValueError, match="held out"):
        GenerateConfig(scenes=1, setup=HELDOUT_SETUPS[0]).validate()
    GenerateConfig(scenes=1, setup=TRAINING_SETUPS[0]).validate()


def test_the_network_view_carries_the_labels_with_the_frame(world):
    spec = make_scene(world, 11, REFS, 2, options=DrawOptions(setup="wide"))
    world.build(spec)
    obs = world.render()
    h, w = obs.rgb.shape[:2]
    centre = np.array([[w / 2, h / 2, 40.0, 18.0, 0.3]])
    outside = np.array([[-500.0, -500.0, 40.0, 18.0, 0.0]])
    files = net_view("s", obs, np.vstack([centre, outside]), outside, 224)
    framing = json.loads(files["sframing.json"])
    assert framing["frame_size"] == [w, h] and framing["scale"] == pytest.approx(scale_for(obs.calibration))
    pos = np.loadtxt(files["scpos.txt"].decode().splitlines()).reshape(-1, 4, 2)
    assert len(pos) == 1 and files["scneg.txt"] == b""
    assert pos[0].mean(axis=0) == pytest.approx([112.0, 112.0], abs=0.6)  # the frame's centre is the crop's
    rgb = cv2.imdecode(np.frombuffer(files["sr.png"], np.uint8), cv2.IMREAD_COLOR)
    assert rgb.shape == (224, 224, 3)
    # the jaw size is the nominal one as the network sees it
    cfg = GenerateConfig(scenes=1, setup="wide")
    assert jaw_for(cfg, spec) * framing["scale"] == pytest.approx(LABEL_JAW_PX)
    assert jaw_for(cfg, replace(spec, camera=replace(spec.camera, calibration=None))) == LABEL_JAW_PX


def test_a_model_frames_by_the_calibration(tiny_model):
    model = OnnxModel(tiny_model)
    assert model.scale(0.004) == pytest.approx(2 * model.scale(0.002))
    assert model.scale(None) == pytest.approx(scale_for(NOMINAL_METRES_PER_PIXEL, model.object_scale))
