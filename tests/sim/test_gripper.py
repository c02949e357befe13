"""sim.gripper / sim.trial: good and bad grasps on a box; grasp depth on a concave mug; the cell's fingers."""

from __future__ import annotations

import numpy as np
import pytest

from sim.cell.fingers import CELL, fingers_from
from sim.gripper import GRASP_DEPTH, MAX_OPENING, PARK_POSITION, TIP_CLEARANCE, Fingers
from sim.labels import LABEL_JAW_PX, LABEL_PAD_PX
from sim.scene import TABLE_Z, LightSpec, ObjectSpec, SceneSpec, TableSpec
from sim.trial import LIFT_HEIGHT, execute

CUBE = 0.05  # cube_small.urdf edge
MUG_SCALE = 0.8


def _single(key: str, position, scale: float = 1.0, mass: float = 0.1, friction: float = 1.0) -> SceneSpec:
    obj = ObjectSpec(0, key, scale, position, (0.0, 0.0, 0.0, 1.0), (0.2, 0.4, 0.9, 1.0), mass, friction)
    return SceneSpec(
        seed=0, objects=[obj], table=TableSpec((0.6, 0.55, 0.5)), light=LightSpec((0.2, 0.1, 1.0))
    )


@pytest.fixture(scope="module")
def cube(world):
    spec = _single("cube_small", (0.02, -0.01, CUBE / 2))
    world.build(spec)
    world.settle()
    spec = world.current_spec()
    world.build(spec)
    obs = world.render()
    uv, _ = obs.camera.project(np.array(spec.objects[0].position))
    px = CUBE / obs.camera.metres_per_pixel(TABLE_Z)
    return spec, obs, uv, px


def test_good_grasp_lifts_the_box(world, cube):
    spec, obs, uv, px = cube
    rect = np.array([uv[0], uv[1], px + LABEL_PAD_PX, LABEL_JAW_PX, 0.0])
    pose = obs.plan(rect)
    assert pose.width == pytest.approx(CUBE, abs=0.008)
    result = execute(world, spec, pose, 0)
    assert result.success and result.reason == "success" and result.lifted == [0]
    assert not result.descent_contact
    z = world.p.getBasePositionAndOrientation(world.object_uids[0])[0][2]
    assert z > CUBE / 2 + 0.8 * LIFT_HEIGHT  # carried up with the gripper


def test_grasp_beside_the_box_misses(world, cube):
    spec, obs, uv, px = cube
    rect = np.array([uv[0] + 2 * px, uv[1], px, LABEL_JAW_PX, 0.0])
    result = execute(world, spec, obs.plan(rect), 0)
    assert not result.success and result.reason == "missed" and result.lifted == []


def test_too_narrow_grasp_lands_on_the_box(world, cube):
    spec, obs, uv, px = cube
    rect = np.array([uv[0], uv[1], 0.5 * px, LABEL_JAW_PX, 0.0])  # fingers come down on the top face
    result = execute(world, spec, obs.plan(rect), 0)
    assert not result.success and result.descent_contact


def test_slippery_heavy_box_is_not_held(world, cube):
    spec, obs, uv, px = cube
    heavy = SceneSpec.from_dict(spec.to_dict())
    heavy.objects[0].mass, heavy.objects[0].friction = 2.0, 0.05
    rect = np.array([uv[0], uv[1], px + LABEL_PAD_PX, LABEL_JAW_PX, 0.0])
    result = execute(world, heavy, obs.plan(rect), 0)
    assert not result.success and result.reason in ("slipped", "dropped")


def test_gripper_is_parked_out_of_view(world, cube):
    spec, obs, _, _ = cube
    world.build(spec)
    assert world.gripper is not None
    pos = world.p.getBasePositionAndOrientation(world.gripper.body)[0]
    np.testing.assert_allclose(pos[:2], PARK_POSITION[:2], atol=1e-6)
    uv, _ = obs.camera.project(np.array(PARK_POSITION))
    assert not (0 <= uv[0] < 224 and 0 <= uv[1] < 224)
    assert world.gripper.gap() == pytest.approx(MAX_OPENING, abs=1e-6)


def test_grasp_depth_of_a_concave_mug(world):
    """The centre pixel of an upright mug sees its inside bottom; the grasp depth comes from the walls."""
    spec = _single("mug", (0.0, 0.0, 0.06), scale=MUG_SCALE)
    world.build(spec)
    world.settle()
    spec = world.current_spec()
    world.build(spec)
    obs = world.render(noise=False)
    ys, xs = np.nonzero(obs.object_mask(0))
    rim = np.nanmax(obs.heights)
    mouth = obs.heights[int(ys.mean()), int(xs.mean())]
    assert rim - mouth > 0.05  # the centre pixel looks deep inside
    lo, hi = (np.array(v) for v in world.p.getAABB(world.object_uids[0]))
    body = min(hi[0] - lo[0], hi[1] - lo[1]) / obs.camera.metres_per_pixel(TABLE_Z)
    uv, _ = obs.camera.project(np.array(spec.objects[0].position))
    rect = np.array([xs.mean() + 0.5, ys.mean() + 0.5, body + LABEL_PAD_PX, LABEL_JAW_PX, 0.0])
    pose = obs.plan(rect)
    assert pose.position[2] == pytest.approx(rim - GRASP_DEPTH, abs=0.01)
    assert execute(world, spec, pose, 0).success


CELL_FINGERS = fingers_from(CELL)  # the simulated cell's Baxter: fingers that close to 16 mm
THIN = 0.012  # m: a cube narrower than the cell's closed gap


@pytest.fixture(scope="module")
def thin_cube(world):
    scale = THIN / CUBE
    spec = _single("cube_small", (0.0, 0.01, THIN / 2), scale=scale)
    world.build(spec)
    world.settle()
    spec = world.current_spec()
    world.build(spec)
    obs = world.render(noise=False)
    uv, _ = obs.camera.project(np.array(spec.objects[0].position))
    px = THIN / obs.camera.metres_per_pixel(TABLE_Z)
    return spec, obs, np.array([uv[0], uv[1], px + LABEL_PAD_PX, LABEL_JAW_PX, 0.0])


def test_fingers_that_close_to_a_gap_miss_what_is_narrower(world, thin_cube):
    """The same rectangle on a 12 mm cube: fingers that close fully lift it, the cell's 16 mm gap closes on air."""
    spec, obs, rect = thin_cube
    assert CELL_FINGERS.closed_gap > THIN
    assert execute(world, spec, obs.plan(rect), 0).success
    pose = obs.plan(rect, CELL_FINGERS)
    assert pose.closed_gap == CELL_FINGERS.closed_gap
    result = execute(world, spec, pose, 0)
    assert not result.success and result.reason == "missed"


def test_tip_clearance_sets_the_lowest_fingertip_height(thin_cube):
    """On a 12 mm cube the grasp depth would take the fingertips below the table: the clearance stops them."""
    _, obs, rect = thin_cube
    assert obs.plan(rect).position[2] == pytest.approx(TABLE_Z + TIP_CLEARANCE)
    assert obs.plan(rect, CELL_FINGERS).position[2] == pytest.approx(TABLE_Z + CELL_FINGERS.tip_clearance)


@pytest.mark.parametrize(
    "fingers, message",
    [(Fingers(closed_gap=-0.001), "closed_gap"), (Fingers(closed_gap=0.09), "closed_gap"), (Fingers(0, 0.05), "tip")],
)
def test_impossible_fingers_are_named(fingers, message):
    with pytest.raises(ValueError, match=message):
        fingers.validate()
