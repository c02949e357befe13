"""Triton model repository: config.pbtxt parsed by Triton's own ModelConfig schema, dims true to the model, CLI flag."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from google.protobuf import text_format
from tritonclient.grpc import model_config_pb2

from export.triton import CONFIG_FILE, MODEL_FILE, TritonOptions, write_triton_repository
from grasp import manifest
from service.standin import StandinConfig, build_standin

CLI_TIMEOUT_S = 300


def parse_config(path: Path) -> model_config_pb2.ModelConfig:
    """Strict parse: an unknown field or a wrong type fails, as Triton's loader would."""
    return text_format.Parse(path.read_text(), model_config_pb2.ModelConfig())


def run_model(path: Path, batch: int) -> dict[str, np.ndarray]:
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    size = sess.get_inputs()[0].shape[2]
    x = np.random.default_rng(0).uniform(0, 255, (batch, 3, size, size)).astype(np.float32)
    return dict(zip(["rects", "scores"], sess.run(["rects", "scores"], {"image": x}), strict=True))


@pytest.fixture(scope="module")
def shipped() -> list[Path]:
    return [manifest.load().path(alias) for alias in ("multi", "single")]  # the grasp-contract models


@pytest.mark.parametrize("index", [0, 1])
def test_repository_of_a_shipped_model(shipped: list[Path], tmp_path: Path, index: int) -> None:
    src = shipped[index]
    meta = {p.key: p.value for p in onnx.load(str(src)).metadata_props}
    options = TritonOptions(max_batch_size=16, preferred_batch_sizes=(4, 8, 16, 64), max_queue_delay_us=500)
    written = write_triton_repository(src, tmp_path / "repo", options)
    model_dir = tmp_path / "repo" / meta["model_name"]
    version = meta["model_version"]
    want = int(version) if version.isdigit() and int(version) > 0 else 1  # "0-untrained" is no Triton version
    assert written.path == model_dir and written.version == want
    assert sorted(p.name for p in model_dir.iterdir()) == [str(want), CONFIG_FILE]
    assert (model_dir / str(want) / MODEL_FILE).read_bytes() == src.read_bytes()
    cfg = parse_config(model_dir / CONFIG_FILE)
    assert cfg.name == meta["model_name"] and cfg.platform == "onnxruntime_onnx"
    assert cfg.max_batch_size == 16
    assert list(cfg.dynamic_batching.preferred_batch_size) == [4, 8, 16]  # 64 > max batch: left out
    assert cfg.dynamic_batching.max_queue_delay_microseconds == 500
    assert [(g.kind, g.count) for g in cfg.instance_group] == [(model_config_pb2.ModelInstanceGroup.KIND_GPU, 1)]
    size = int(meta["input_size"])
    (inp,) = cfg.input
    assert (inp.name, inp.data_type, list(inp.dims)) == ("image", model_config_pb2.TYPE_FP32, [3, size, size])
    # The dims the config promises hold for a full batch run by onnxruntime.
    out = run_model(model_dir / str(want) / MODEL_FILE, cfg.max_batch_size)
    assert {o.name: [cfg.max_batch_size, *o.dims] for o in cfg.output} == \
        {k: list(v.shape) for k, v in out.items()}
    assert all(o.data_type == model_config_pb2.TYPE_FP32 for o in cfg.output)


def test_integer_model_version_names_the_version_folder(shipped: list[Path], tmp_path: Path) -> None:
    proto = onnx.load(str(shipped[0]))
    for p in proto.metadata_props:
        if p.key == "model_version":
            p.value = "7"
    onnx.save(proto, str(tmp_path / "m.onnx"))
    written = write_triton_repository(tmp_path / "m.onnx", tmp_path / "repo")
    assert written.version == 7 and (written.path / "7" / MODEL_FILE).is_file()
    assert parse_config(written.path / CONFIG_FILE).max_batch_size == TritonOptions().max_batch_size


def test_fixed_batch_model_gets_no_batcher(tmp_path: Path) -> None:
    proto = build_standin("singlegrasp", StandinConfig(width=8))
    proto.graph.input[0].type.tensor_type.shape.dim[0].dim_value = 1  # batch fixed at 1
    onnx.save(proto, str(tmp_path / "fixed.onnx"))
    written = write_triton_repository(tmp_path / "fixed.onnx", tmp_path / "repo")
    cfg = parse_config(written.path / CONFIG_FILE)
    assert cfg.max_batch_size == 0 and not cfg.HasField("dynamic_batching")
    (inp,) = cfg.input
    assert list(inp.dims)[0] == 1 and len(inp.dims) == 4
    out = run_model(tmp_path / "fixed.onnx", 1)
    assert {o.name: list(o.dims) for o in cfg.output} == {k: list(v.shape) for k, v in out.items()}


def test_rejects_a_model_outside_the_contract(shipped: list[Path], tmp_path: Path) -> None:
    proto = onnx.load(str(shipped[0]))
    proto.graph.input[0].name = "pixels"
    for node in proto.graph.node:
        node.input[:] = ["pixels" if i == "image" else i for i in node.input]
    onnx.save(proto, str(tmp_path / "bad.onnx"))
    with pytest.raises(ValueError, match="not 'image'"):
        write_triton_repository(tmp_path / "bad.onnx", tmp_path / "repo")
    assert not (tmp_path / "repo").exists()


def test_grasp_export_triton_flag(tmp_path: Path) -> None:
    from grasp.models import build_model, save_checkpoint

    save_checkpoint(tmp_path / "m.pt", build_model("singlegrasp", {"width_mult": 0.125}), metrics={"top1": 0.5})
    done = subprocess.run(
        [sys.executable, "-m", "grasp_cli.main", "export", "m.pt", "--out", "m.onnx", "--version", "3",
         "--triton", "triton-repo"], capture_output=True, text=True, cwd=tmp_path, timeout=CLI_TIMEOUT_S,
        check=False)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    model_dir = tmp_path / "triton-repo" / "singlegrasp"
    assert (tmp_path / report["triton"]["path"]).resolve() == model_dir.resolve()
    assert (model_dir / "3" / MODEL_FILE).read_bytes() == (tmp_path / "m.onnx").read_bytes()
    cfg = parse_config(model_dir / CONFIG_FILE)
    assert cfg.name == "singlegrasp" and cfg.max_batch_size == TritonOptions().max_batch_size
    assert [list(o.dims) for o in cfg.output] == [[1, 5], [1]]
