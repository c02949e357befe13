"""``grasp train``'s flags -> TrainConfig: --hypotheses lands in the model config that the checkpoint keeps."""

from __future__ import annotations

from grasp_cli.main import build_parser
from grasp_cli.train import config_from_args


def _config(*argv: str):
    return config_from_args(build_parser().parse_args(["train", "--model", "singlegrasp", *argv]))


def test_hypotheses_join_the_model_config():
    cfg = _config("--model-config", '{"backbone": "lite0"}', "--hypotheses", "6")
    assert cfg.model == {"backbone": "lite0", "hypotheses": 6}


def test_without_hypotheses_the_model_config_is_as_given():
    assert _config("--model-config", '{"backbone": "lite0"}').model == {"backbone": "lite0"}
