"""grasp.losses: the differentiable oriented IoU in torch, its gradients, and the training losses."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from grasp import geometry
from grasp.losses import best_match_loss, hypothesis_loss, iou_loss, pair_losses, rect_iou, to_corners, wrap_angle

TORCH_IOU_TOL = 1e-4


def t64(x) -> torch.Tensor:
    return torch.tensor(np.asarray(x, dtype=np.float64).reshape(-1, 5), dtype=torch.float64)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_rect_iou_matches_shapely(rect_pairs, check_against_reference, dtype):
    def torch_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            out = rect_iou(torch.tensor(a, dtype=dtype), torch.tensor(b, dtype=dtype))
        assert out.dtype == dtype
        return out.double().numpy()

    errors = check_against_reference(rect_pairs, torch_iou, TORCH_IOU_TOL)
    assert max(errors.values()) <= TORCH_IOU_TOL, errors


def test_rect_iou_float32_near_identical():
    """float32 rectangles a hair apart (the converged regime of training) keep IoU close to 1."""
    rng = np.random.default_rng(0)
    n = 2000
    a = np.column_stack([rng.uniform(0, 224, (n, 2)), rng.uniform(5, 80, n), rng.uniform(5, 40, n),
                         rng.uniform(-np.pi / 2, np.pi / 2, n)]).astype(np.float32)
    b = (a + rng.normal(0, 1e-4, a.shape)).astype(np.float32)
    got = rect_iou(torch.from_numpy(a), torch.from_numpy(b)).double().numpy()
    ref = geometry.rect_iou(a.astype(np.float64), b.astype(np.float64))
    assert np.abs(got - ref).max() <= TORCH_IOU_TOL


def test_to_corners_matches_numpy():
    rng = np.random.default_rng(1)
    r = np.column_stack([rng.uniform(0, 100, (50, 2)), rng.uniform(1, 40, (50, 2)), rng.uniform(-4, 4, 50)])
    assert np.allclose(to_corners(t64(r)).numpy(), geometry.to_corners(r), atol=1e-12)


def overlapping_pairs(n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Generic overlapping pairs (n, 5) in float64: different sizes and angles, centres close."""
    rng = np.random.default_rng(seed)
    a = np.column_stack([rng.uniform(40, 60, (n, 2)), rng.uniform(15, 40, (n, 2)), rng.uniform(-1.5, 1.5, n)])
    b = np.column_stack([a[:, :2] + rng.uniform(-6, 6, (n, 2)), rng.uniform(15, 40, (n, 2)),
                         rng.uniform(-1.5, 1.5, n)])
    return t64(a).requires_grad_(), t64(b).requires_grad_()


def test_gradcheck_on_generic_overlapping_pairs():
    a, b = overlapping_pairs(12, seed=2)
    iou = rect_iou(a, b).detach()
    assert torch.all((iou > 0.05) & (iou < 0.95))
    assert torch.autograd.gradcheck(rect_iou, (a, b), eps=1e-6, atol=1e-6, rtol=1e-4)
    assert torch.autograd.gradcheck(iou_loss, (a, b), eps=1e-6, atol=1e-6, rtol=1e-4)


def test_gradient_direction_increases_overlap():
    """A small step along the IoU gradient raises the IoU (the loss can be descended)."""
    a, b = overlapping_pairs(20, seed=3)
    iou = rect_iou(a, b)
    iou.sum().backward()
    with torch.no_grad():
        stepped = rect_iou(a + 1e-3 * a.grad, b)
    assert torch.all(stepped > iou.detach())


def _w(r: list[float], w: float) -> list[float]:
    return [r[0], r[1], w, r[3], r[4]]


BASE = [50.0, 40.0, 30.0, 12.0, 0.4]
DEGENERATE = {
    "identical": (BASE, BASE),
    "identical_theta_plus_pi": (BASE, [*BASE[:4], BASE[4] + math.pi]),
    "disjoint": (BASE, [150.0, 140.0, 30.0, 12.0, -0.2]),
    "nested": (BASE, [50.0, 40.0, 8.0, 4.0, 1.1]),
    "nested_same_angle": (BASE, [52.0, 40.0, 10.0, 6.0, 0.4]),
    "touching_edge": (BASE, [50.0 + 30.0 * math.cos(0.4), 40.0 - 30.0 * math.sin(0.4), 30.0, 12.0, 0.4]),
    "touching_corner": ([10.0, 10.0, 4.0, 2.0, 0.0], [14.0, 8.0, 4.0, 2.0, 0.0]),
    "axis_aligned_collinear": ([10.0, 10.0, 4.0, 2.0, 0.0], [12.0, 10.0, 4.0, 2.0, 0.0]),
    "zero_width": (BASE, _w(BASE, 0.0)),
    "both_zero_area": (_w(BASE, 0.0), [50.0, 40.0, 0.0, 0.0, 0.0]),
    "zero_area_point": ([5.0, 5.0, 0.0, 0.0, 0.0], [5.0, 5.0, 0.0, 0.0, 0.0]),
}


@pytest.mark.parametrize("kind", list(DEGENERATE))
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_finite_gradients_for_degenerate_pairs(kind, dtype):
    ra, rb = DEGENERATE[kind]
    a = torch.tensor([ra], dtype=dtype, requires_grad=True)
    b = torch.tensor([rb], dtype=dtype, requires_grad=True)
    iou = rect_iou(a, b)
    loss = iou_loss(a, b)
    assert torch.isfinite(iou).all() and torch.isfinite(loss).all()
    (iou.sum() + loss.sum()).backward()
    assert torch.isfinite(a.grad).all() and torch.isfinite(b.grad).all(), (a.grad, b.grad)
    expected = geometry.rect_iou(np.array([ra]), np.array([rb]))[0]
    assert iou.item() == pytest.approx(expected, abs=TORCH_IOU_TOL)


def test_iou_loss_values():
    a = t64(BASE)
    assert iou_loss(a, a).item() == pytest.approx(0.0, abs=1e-6)
    far = t64([150.0, 140.0, 30.0, 12.0, -0.2])
    assert iou_loss(far, a).item() > 1.0  # 1 - IoU plus the distance term
    # disjoint: the distance term still pulls the prediction towards the target
    p = far.clone().requires_grad_()
    iou_loss(p, a).sum().backward()
    toward = a[0, :2] - far[0, :2]
    assert torch.dot(-p.grad[0, :2], toward) > 0


def test_best_match_loss_picks_the_best_ground_truth():
    pred = t64([BASE, [100.0, 100.0, 20.0, 10.0, 0.0]])
    gt = torch.zeros(2, 3, 5, dtype=torch.float64)
    gt[0, 0] = t64([150.0, 140.0, 30.0, 12.0, -0.2])[0]
    gt[0, 1] = pred[0]
    gt[1, 0] = pred[1]
    gt[1, 1] = t64([100.0, 100.0, 20.0, 10.0, math.pi / 2])[0]  # a second valid grasp: no averaging
    mask = torch.tensor([[True, True, False], [True, True, False]])
    assert best_match_loss(pred, gt, mask).item() == pytest.approx(0.0, abs=1e-6)
    # masking out the matching ground truth leaves only the far (or crossed) one
    mask_other = torch.tensor([[True, False, False], [False, True, False]])
    assert best_match_loss(pred, gt, mask_other).item() > 0.5
    # the MSE variant uses (cos 2t, sin 2t): theta and theta + pi are the same
    turned = pred.clone()
    turned[:, 4] += math.pi
    assert best_match_loss(turned, gt, mask, kind="mse").item() == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="unknown loss"):
        best_match_loss(pred, gt, mask, kind="l1")


LABEL_A = [80.0, 112.0, 40.0, 20.0, 0.0]
LABEL_B = [144.0, 112.0, 40.0, 20.0, math.pi / 2]  # a second valid grasp of the same image


def _two_labels() -> tuple[torch.Tensor, torch.Tensor]:
    gt = torch.zeros(1, 3, 5, dtype=torch.float64)
    gt[0, :2] = t64([LABEL_A, LABEL_B])
    return gt, torch.tensor([[True, True, False]])


def test_winner_takes_all_has_no_pull_toward_the_mean_of_two_labels():
    gt, mask, kind = *_two_labels(), "mse"  # smooth at a perfect match (1 - IoU has a kink there)
    pred = t64([LABEL_A, LABEL_B])[None].requires_grad_(True)  # (1, K=2, 5): one hypothesis on each label
    hypothesis_loss(pred, torch.zeros(1, 2, dtype=torch.float64), gt, mask, kind)["reg"].backward()
    assert float(pred.grad.abs().max()) < 1e-6
    # plain regression onto every label of the image (averaged) pulls each hypothesis toward the other label
    plain = pred.detach().clone().requires_grad_(True)
    pair_losses(plain, gt, mask, kind).masked_fill(~mask[:, None], 0)[..., :2].mean().backward()
    mean_xy = (gt[0, 0, :2] + gt[0, 1, :2]) / 2
    for k in range(2):
        assert torch.dot(-plain.grad[0, k, :2], mean_xy - plain[0, k, :2].detach()) > 0


def test_the_winner_gets_the_regression_and_the_others_epsilon():
    gt, mask = _two_labels()
    off = t64([LABEL_A])[0] + t64([[4.0, 0.0, 0.0, 0.0, 0.0]])[0]
    pred = torch.stack([off, off + t64([[20.0, 0.0, 0.0, 0.0, 0.0]])[0]])[None].requires_grad_(True)
    terms = hypothesis_loss(pred, torch.zeros(1, 2, dtype=torch.float64), gt, mask, "mse", epsilon=0.1)
    terms["reg"].backward()
    g = pred.grad[0, :, 0]
    assert g[0] > 0 and g[1] > 0  # both move toward label A (their nearest), not toward B or the middle
    # d/dx of (dx/224)^2 is 2 dx / 224^2: the winner (dx 4) weighs 0.9, the other (dx 24) 0.1
    assert float(g[0]) == pytest.approx(0.9 * 2 * 4 / 224**2) and float(g[1]) == pytest.approx(0.1 * 2 * 24 / 224**2)


def test_one_hypothesis_is_the_best_match_loss_without_confidence():
    gt, mask = _two_labels()
    pred = t64([[90.0, 100.0, 30.0, 20.0, 0.4]])
    terms = hypothesis_loss(pred[:, None], torch.zeros(1, 1, dtype=torch.float64), gt, mask, "iou")
    assert float(terms["total"]) == pytest.approx(float(best_match_loss(pred, gt, mask, "iou")))
    assert float(terms["conf"]) == 0.0


def test_confidence_learns_which_hypothesis_meets_the_metric():
    gt, mask = _two_labels()
    near_b = t64([LABEL_B])[0] + t64([[3.0, -2.0, 4.0, 0.0, 0.2]])[0]  # IoU > 0.25, 11 degrees off: correct
    wrong_angle = t64([LABEL_A])[0] + t64([[0.0, 0.0, 0.0, 0.0, 0.7]])[0]  # 40 degrees off every label
    pred = torch.stack([near_b, wrong_angle])[None]
    agree = torch.tensor([[4.0, -4.0]], dtype=torch.float64)
    terms = {sign: hypothesis_loss(pred, sign * agree, gt, mask, "mse", confidence_weight=2.0)["conf"]
             for sign in (1, -1)}
    assert float(terms[1]) == pytest.approx(2.0 * float(torch.nn.functional.softplus(torch.tensor(-4.0))))
    assert float(terms[-1]) > 10 * float(terms[1])


def test_torch_wrap_angle_range():
    base = torch.tensor([-math.pi / 2, math.pi / 2, -math.pi, math.pi, 0.0, 10.0, -10.0], dtype=torch.float64)
    t = torch.cat([base, torch.nextafter(base, torch.full_like(base, 100.0)),
                   torch.nextafter(base, torch.full_like(base, -100.0)),
                   torch.linspace(-50, 50, 10_001, dtype=torch.float64)])
    w = wrap_angle(t)
    assert torch.all((w >= -math.pi / 2) & (w < math.pi / 2))
    assert np.allclose(geometry.angle_diff(w.numpy(), t.numpy()), 0.0, atol=1e-9)
