"""sim.randomise.DrawOptions: object scale and camera-height ranges, tools as objects; defaults change nothing."""

from __future__ import annotations

import numpy as np
import pytest

from sim.objects import parse_objects
from sim.randomise import DrawOptions, draw_scene
from sim.spec import ToolSceneSpec, is_tool
from sim.tools import TOOL_CLASSES, draw_tool

REFS = parse_objects("0-899")


def _draw(options: DrawOptions | None = None, seed: int = 5, n: int = 6):
    args = (np.random.default_rng(seed), REFS, n, "randomised", True, 224, seed)
    return draw_scene(*args) if options is None else draw_scene(*args, options)


def test_default_options_draw_the_same_scene():
    assert _draw(DrawOptions()).to_json() == _draw().to_json()


def test_a_fixed_scale_multiplies_every_object_and_changes_nothing_else():
    base, big = _draw(), _draw(DrawOptions(object_scale=(2.0, 2.0)))
    assert [o.scale for o in big.objects] == [2.0 * o.scale for o in base.objects]
    assert [o.position for o in big.objects] == [o.position for o in base.objects]
    assert big.camera == base.camera and big.light == base.light


def test_a_scale_range_is_drawn_per_object_within_it():
    spec = _draw(DrawOptions(object_scale=(0.5, 2.0)), n=40)
    scales = np.array([o.scale for o in spec.objects])
    assert scales.min() >= 0.55 * 0.5 and scales.max() <= 0.8 * 2.0
    assert scales.min() < 0.55 and scales.max() > 0.8  # the range widens the catalogue's 0.55-0.8


def test_camera_height_range():
    heights = [_draw(DrawOptions(camera_height=(0.9, 1.1)), seed=s).camera.distance for s in range(20)]
    assert min(heights) >= 0.9 and max(heights) <= 1.1 and max(heights) - min(heights) > 0.05


def test_tools_as_objects_round_trip():
    spec = _draw(DrawOptions(tool_fraction=0.5, object_scale=(1.5, 1.5)), n=12)
    assert isinstance(spec, ToolSceneSpec)
    tools = [o for o in spec.objects if is_tool(o)]
    assert 0 < len(tools) < len(spec.objects)
    assert {spec.tools[o.key].cls for o in tools} <= set(TOOL_CLASSES)
    assert all(o.scale == 1.5 for o in tools)
    assert ToolSceneSpec.from_json(spec.to_json()).to_json() == spec.to_json()
    assert all(is_tool(o) for o in _draw(DrawOptions(tool_fraction=1.0)).objects)


def test_a_scaled_tool_is_larger():
    shape = draw_tool(np.random.default_rng(0), "wrench")
    assert shape.scaled(1.0) is shape
    assert shape.scaled(2.0).length == pytest.approx(2 * shape.length)


@pytest.mark.parametrize(
    ("options", "randomise", "message"),
    [
        (DrawOptions(object_scale=(2.0, 1.0)), True, "object scale"),
        (DrawOptions(object_scale=(0.0, 1.0)), True, "object scale"),
        (DrawOptions(camera_height=(0.2, 0.7)), True, "camera height"),
        (DrawOptions(camera_height=(0.6, 1.5)), True, "camera height"),
        (DrawOptions(camera_height=(0.8, 0.9)), False, "randomised"),
        (DrawOptions(tool_fraction=1.5), True, "tool fraction"),
        (DrawOptions(tool_fraction=0.5, tool_classes=("saw",)), True, "tool classes"),
    ],
)
def test_bad_options_are_named(options, randomise, message):
    with pytest.raises(ValueError, match=message):
        options.validate(randomise)
