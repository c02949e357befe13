"""``grasp train``'s flags -> TrainConfig: --hypotheses lands in the model config that the checkpoint keeps; flags
left out take the model's defaults (the detector's schedule is its own)."""

from __future__ import annotations

from grasp.training.train import ARCH_DEFAULTS, TrainConfig
from grasp_cli.main import build_parser
from grasp_cli.train import config_from_args


def _config(*argv: str, model: str = "singlegrasp"):
    return config_from_args(build_parser().parse_args(["train", "--model", model, *argv]))


def test_flags_left_out_take_the_models_defaults():
    assert _config() == TrainConfig(arch="singlegrasp")
    detector = _config(model="objdet")
    assert detector == TrainConfig.defaults("objdet") and detector.arch == "objdet"
    assert {k: getattr(detector, k) for k in ARCH_DEFAULTS["objdet"]} == ARCH_DEFAULTS["objdet"]
    assert detector.epochs != TrainConfig().epochs and detector.warmup_steps > 0
    given = _config("--epochs", "2", "--lr", "0.01", "--data", "a", "b", "--time-limit-s", "60", model="objdet")
    assert (given.epochs, given.lr, given.data, given.time_limit_s) == (2, 0.01, ["a", "b"], 60.0)
    assert given.batch_size == ARCH_DEFAULTS["objdet"]["batch_size"]


def test_hypotheses_join_the_model_config():
    cfg = _config("--model-config", '{"backbone": "lite0"}', "--hypotheses", "6")
    assert cfg.model == {"backbone": "lite0", "hypotheses": 6}


def test_without_hypotheses_the_model_config_is_as_given():
    assert _config("--model-config", '{"backbone": "lite0"}').model == {"backbone": "lite0"}
