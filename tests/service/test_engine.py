"""The engine on real onnxruntime sessions: micro-batches, parallel sessions, deadlines, bounds, contract."""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator
from concurrent.futures import CancelledError
from dataclasses import replace
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from onnx import TensorProto, helper

from grasp import manifest
from grasp.onnx_contract import CPU, OUTPUT_NAMES, Placement, ProviderError, open_session, session_options
from service.engine import (
    Engine,
    EngineConfig,
    ModelRunner,
    RunStats,
    find_models,
    read_model_info,
)
from service.errors import ErrorKind, ServiceError
from service.metrics import Metrics
from service.standin import write_standin_models

WAIT_S = 30.0


def _image(size: int = 224) -> np.ndarray:
    return np.random.default_rng(0).integers(0, 256, (size, size, 3), dtype=np.uint8)


def _far() -> float:
    return time.monotonic() + WAIT_S


def _record(rects: np.ndarray, scores: np.ndarray, stats: RunStats) -> tuple[RunStats, str, tuple]:
    return stats, threading.current_thread().name, (rects.shape, scores.shape)


def _outputs(rects: np.ndarray, scores: np.ndarray, stats: RunStats) -> tuple[np.ndarray, np.ndarray, int]:
    return rects.copy(), scores.copy(), stats.batch_size


@pytest.fixture()
def runner_factory(slow_models_dir: Path) -> Iterator:
    runners: list[ModelRunner] = []

    def make(**config) -> ModelRunner:
        info = read_model_info(slow_models_dir / "multigrasp.onnx")
        runner = ModelRunner(info, EngineConfig(warmup_runs=1, **config), Metrics())
        runner.start()
        runners.append(runner)
        return runner

    yield make
    for r in runners:
        r.close()


def test_micro_batch_fills_up_to_max_batch(runner_factory):
    runner = runner_factory(sessions=1, max_batch=4, max_wait_ms=500, queue_size=8)
    futures = [runner.submit(_image(), _far(), _record) for _ in range(4)]
    results = [f.result(WAIT_S) for f in futures]
    assert [stats.batch_size for stats, _, _ in results] == [4, 4, 4, 4]
    assert len({stats.inference_s for stats, _, _ in results}) == 1  # one run
    assert results[0][2][1][0] > 0  # scores (K,) per image


def test_micro_batch_waits_at_most_max_wait_from_the_first_request(runner_factory):
    max_wait_ms = 150
    runner = runner_factory(sessions=1, max_batch=8, max_wait_ms=max_wait_ms, queue_size=8)
    t0 = time.monotonic()
    stats, _, _ = runner.submit(_image(), _far(), _record).result(WAIT_S)
    assert stats.batch_size == 1
    assert stats.queue_s >= max_wait_ms / 1000 * 0.95
    assert time.monotonic() - t0 >= max_wait_ms / 1000


def test_parallel_sessions_all_take_work(runner_factory):
    runner = runner_factory(sessions=2, max_batch=1, queue_size=16)
    futures = [runner.submit(_image(), _far(), _record) for _ in range(10)]
    results = [f.result(WAIT_S) for f in futures]
    assert {name for _, name, _ in results} == {"multi-session-0", "multi-session-1"}
    assert all(stats.batch_size == 1 for stats, _, _ in results)


def test_expired_and_cancelled_jobs_are_dropped_before_compute(runner_factory):
    runner = runner_factory(sessions=1, max_batch=1, queue_size=8)
    computed: list[int] = []

    def finish(i: int):
        def f(rects, scores, stats):
            computed.append(i)
            return i
        return f

    busy = [runner.submit(_image(), _far(), finish(i)) for i in range(3)]
    expired = runner.submit(_image(), time.monotonic() + 0.01, finish(100))
    cancelled = runner.submit(_image(), _far(), finish(200))
    assert cancelled.cancel()
    last = runner.submit(_image(), _far(), finish(3))
    assert [f.result(WAIT_S) for f in busy] + [last.result(WAIT_S)] == [0, 1, 2, 3]
    with pytest.raises(ServiceError) as info:
        expired.result(WAIT_S)
    assert info.value.kind is ErrorKind.DEADLINE_EXCEEDED and "not computed" in info.value.message
    with pytest.raises(CancelledError):
        cancelled.result(0)
    assert computed == [0, 1, 2, 3]


def test_admission_is_bounded_and_says_when_to_retry(runner_factory):
    runner = runner_factory(sessions=1, max_batch=2, queue_size=3)
    assert runner.capacity == 3 + 1 * 2
    with runner.admit(), runner.admit(), runner.admit(), runner.admit(), runner.admit():
        with pytest.raises(ServiceError) as info, runner.admit():
            pass
        assert info.value.kind is ErrorKind.QUEUE_FULL and info.value.retry_after_s >= 1
    with runner.admit():  # all released again
        pass


def test_close_fails_queued_jobs_with_not_ready(runner_factory):
    runner = runner_factory(sessions=1, max_batch=1, queue_size=16)
    futures = [runner.submit(_image(), _far(), _record) for _ in range(8)]
    runner.close()
    outcomes = []
    for f in futures:
        try:
            f.result(WAIT_S)
            outcomes.append("done")
        except ServiceError as e:
            outcomes.append(e.kind)
    # Whatever had started finishes; everything still queued fails, none hangs.
    first = outcomes.index(ErrorKind.NOT_READY)
    assert set(outcomes[:first]) <= {"done"} and set(outcomes[first:]) == {ErrorKind.NOT_READY}
    with pytest.raises(ServiceError):
        runner.submit(_image(), _far(), _record)


def test_session_thread_settings():
    so = session_options(3)
    assert so.intra_op_num_threads == 3 and so.inter_op_num_threads == 1
    assert so.get_session_config_entry("session.intra_op.allow_spinning") == "0"


def test_engine_resolves_names_and_aliases(models_dir):
    engine = Engine(find_models(models_dir), EngineConfig(), Metrics())
    assert engine.runner("multi") is engine.runner("multigrasp")
    assert engine.runner("single").info.name == "singlegrasp"
    assert replace(engine.runner("multi").info, name="multigrasp-avg").alias == "multi-avg"  # an averaged export
    with pytest.raises(ServiceError) as info:
        engine.runner("triple")
    assert info.value.kind is ErrorKind.INVALID_ARGUMENT and "multi" in info.value.message


def test_find_models_needs_contract_conforming_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="no ONNX models"):
        find_models(tmp_path)
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 3, 8, 8])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 3, 8, 8])
    graph = helper.make_graph([helper.make_node("Relu", ["x"], ["y"])], "wrong", [x], [y])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 9
    onnx.save(model, tmp_path / "wrong.onnx")
    with pytest.raises(ValueError, match="does not follow the ONNX model contract") as info:
        find_models(tmp_path)
    assert "'image'" in str(info.value) and "model_name" in str(info.value)


def _ship_standins(store: Path, standins: list[Path], aliases: tuple[str, ...]) -> None:
    """``standins`` shipped into ``store`` under ``aliases`` (through grasp.manifest.ship, as a recipe ships)."""
    for path, alias in zip(standins, aliases, strict=True):
        info = read_model_info(path)
        entry = {"name": f"{info.name}-v{info.version}", "role": "stand-in", "alias": alias, "version": info.version,
                 "recipe": "recipes/standin.yaml", "source_commit": "standin"}
        manifest.ship(store, entry, path, default=aliases[0])


def test_a_store_serves_what_its_manifest_lists_and_refuses_what_disagrees(tmp_path):
    standins = write_standin_models(tmp_path / "standins")  # multigrasp.onnx, singlegrasp.onnx
    store = tmp_path / "store"
    _ship_standins(store, standins, ("multi", "single"))
    assert [(i.alias, i.path.parent) for i in find_models(store)] == [("multi", store), ("single", store)]
    stray = store / "multigrasp.onnx"
    stray.write_bytes(standins[0].read_bytes())
    with pytest.raises(ValueError, match="multigrasp.onnx not in manifest.json"):
        find_models(store)
    stray.unlink()
    manifest.load(store).path("single").unlink()
    with pytest.raises(ValueError, match="names files that are not in"):
        find_models(store)
    wrong = tmp_path / "wrong"
    _ship_standins(wrong, standins[1:], ("multi",))  # a single-grasp file listed as "multi"
    with pytest.raises(ValueError, match="makes it single version .*, the manifest says multi"):
        find_models(wrong)


@pytest.mark.skipif("CUDAExecutionProvider" in ort.get_available_providers(), reason="this onnxruntime has CUDA")
@pytest.mark.parametrize("provider", ["cuda", "tensorrt"])
def test_a_gpu_provider_that_is_not_there_fails_when_the_engine_is_built(models_dir, provider):
    with pytest.raises(ProviderError) as info:
        Engine(find_models(models_dir), EngineConfig(placement=Placement(provider)), Metrics())
    message = str(info.value)
    assert f"execution provider {provider!r}" in message and "not available" in message
    assert "CPUExecutionProvider" in message and "gpu extra" in message and "provider=cpu" in message


def test_io_binding_gives_the_outputs_of_a_plain_run(runner_factory, slow_models_dir):
    runner = runner_factory(sessions=1, max_batch=4, max_wait_ms=500, queue_size=8, io_binding=True)
    assert runner.execution["io_binding"] is True
    images = [np.random.default_rng(i).integers(0, 256, (224, 224, 3), dtype=np.uint8) for i in range(4)]
    bound = [f.result(WAIT_S) for f in [runner.submit(img, _far(), _outputs) for img in images]]
    assert [b for _, _, b in bound] == [4, 4, 4, 4]  # one batch, through the binding
    sess = open_session(slow_models_dir / "multigrasp.onnx", CPU, intra_op_threads=1)
    x = np.stack(images).transpose(0, 3, 1, 2).astype(np.float32)
    rects, scores = sess.run(list(OUTPUT_NAMES), {"image": x})
    for i, (r, s, _) in enumerate(bound):
        np.testing.assert_allclose(r, rects[i], rtol=1e-5, atol=1e-4)
        np.testing.assert_allclose(s, scores[i], rtol=1e-5, atol=1e-6)


def test_the_runner_reports_where_it_runs_and_warms_every_batch_size_it_needs(runner_factory):
    runner = runner_factory(sessions=1, max_batch=4)
    assert runner.execution == {"provider": "cpu", "device": "cpu", "precision": "fp32", "io_binding": False,
                                "onnxruntime_providers": ["CPUExecutionProvider"]}
    assert runner.warmup_batches() == [1, 4]


def test_fp16_on_the_cpu_runs_a_converted_graph_close_to_fp32(runner_factory):
    runner = runner_factory(sessions=1, max_batch=2, max_wait_ms=500, placement=Placement(precision="fp16"))
    plain = runner_factory(sessions=1, max_batch=2, max_wait_ms=500)
    assert runner.execution["precision"] == "fp16"
    img = _image()
    r16, s16, _ = runner.submit(img, _far(), _outputs).result(WAIT_S)
    r32, s32, _ = plain.submit(img, _far(), _outputs).result(WAIT_S)
    assert r16.dtype == np.float32 and r16.shape == r32.shape  # fp32 inputs and outputs kept
    assert 0 < np.abs(s16 - s32).max() < 0.02  # really another graph, and close


def test_a_reserved_request_is_admitted_past_the_capacity_and_queued(runner_factory):
    """A stream's frame (admit(reserved=True)) gets in while one-off requests are refused at capacity."""
    runner = runner_factory(sessions=1, max_batch=1, queue_size=1)
    with contextlib.ExitStack() as held:
        for _ in range(runner.capacity):
            held.enter_context(runner.admit())
        with pytest.raises(ServiceError) as info, runner.admit():
            pass
        assert info.value.kind is ErrorKind.QUEUE_FULL
        with runner.admit(reserved=True):
            assert runner.admitted == runner.capacity + 1
            with pytest.raises(ServiceError), runner.admit():  # still full for the others
                pass
            futures = [runner.submit(_image(), _far(), _record) for _ in range(runner.capacity + 1)]
            assert all(f.result(WAIT_S) for f in futures)
    assert runner.admitted == 0
