"""grasp.onnx_contract: placements, the providers list onnxruntime gets, and sessions opened on the CPU."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest

from grasp.onnx_contract import (
    CPU,
    INPUT_NAME,
    OUTPUT_NAMES,
    BoundRunner,
    Placement,
    ProviderError,
    check_available,
    open_session,
)


def test_placements_name_their_provider_device_and_precision():
    assert CPU.describe() == {"provider": "cpu", "device": "cpu", "precision": "fp32"}
    assert Placement("cuda", 1, "fp16").describe() == {"provider": "cuda", "device": "cuda:1", "precision": "fp16"}
    with pytest.raises(ProviderError, match="unknown provider 'rocm'"):
        Placement("rocm")
    with pytest.raises(ProviderError, match="unknown precision"):
        Placement(precision="int8")


def test_fallback_order_and_provider_options():
    assert CPU.providers() == [("CPUExecutionProvider", {})]
    cuda = Placement("cuda", 1).providers()
    assert [name for name, _ in cuda] == ["CUDAExecutionProvider", "CPUExecutionProvider"]
    assert cuda[0][1]["device_id"] == 1
    trt = Placement("tensorrt", 0, "fp16", Path("/cache")).providers(max_batch=32, input_size=224)
    assert [name for name, _ in trt] == ["TensorrtExecutionProvider", "CUDAExecutionProvider",
                                         "CPUExecutionProvider"]
    opts = trt[0][1]
    assert opts["trt_fp16_enable"] is True and opts["trt_engine_cache_path"] == "/cache"
    assert opts["trt_profile_min_shapes"] == "image:1x3x224x224"
    assert opts["trt_profile_max_shapes"] == opts["trt_profile_opt_shapes"] == "image:32x3x224x224"
    assert Placement("tensorrt").providers()[0][1]["trt_fp16_enable"] is False
    yolo = Placement("tensorrt").providers(1, 640, input_name="images")[0][1]  # an Ultralytics detector
    assert yolo["trt_profile_min_shapes"] == yolo["trt_profile_max_shapes"] == "images:1x3x640x640"
    # TensorRT takes fp16 as a build flag; the other providers run a converted graph
    assert not Placement("tensorrt", precision="fp16").converts_to_fp16
    assert Placement("cuda", precision="fp16").converts_to_fp16 and Placement(precision="fp16").converts_to_fp16


@pytest.mark.skipif("CUDAExecutionProvider" in ort.get_available_providers(), reason="this onnxruntime has CUDA")
def test_open_session_refuses_a_missing_provider(shipped_multigrasp):
    with pytest.raises(ProviderError, match="'cuda' .* is not available"):
        open_session(shipped_multigrasp, Placement("cuda"))


def test_open_session_and_io_binding_on_the_cpu(shipped_multigrasp):
    sess = open_session(shipped_multigrasp, CPU, intra_op_threads=1)
    assert sess.get_providers() == ["CPUExecutionProvider"]
    x = np.random.default_rng(0).integers(0, 256, (3, 3, 224, 224)).astype(np.float32)
    plain = sess.run(list(OUTPUT_NAMES), {INPUT_NAME: x})
    bound = BoundRunner(sess, CPU, INPUT_NAME, list(OUTPUT_NAMES))
    other = x[::-1].copy()  # same shape, other images: the reused input buffer must take the new data
    for batch in (x, other, x):
        got = bound.run(batch)
        want = sess.run(list(OUTPUT_NAMES), {INPUT_NAME: batch})
        assert [g.shape for g in got] == [p.shape for p in plain]
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)
    assert not np.array_equal(bound.run(other)[1], plain[1])
    smaller = bound.run(x[:1])  # a new batch size through the same binding
    np.testing.assert_array_equal(smaller[1], sess.run(["scores"], {INPUT_NAME: x[:1]})[0])


def test_fp16_conversion_without_the_onnx_package_fails_at_the_check(monkeypatch):
    check_available(Placement(precision="fp16"))  # onnx is installed here
    monkeypatch.setitem(sys.modules, "onnx", None)  # as on a host with only the serve extra
    with pytest.raises(ProviderError, match="fp16 on cpu converts the graph, which needs the onnx package"):
        check_available(Placement(precision="fp16"))
    check_available(CPU)  # fp32 needs no onnx
