"""The ONNX model contract of the grasp networks, and the one way to open an onnxruntime session on a model.

Contract (written by ``export/onnx_export.py``; read by ``service/``, ``sim/``, ``export/triton.py``
and ``grasp.evaluation``):

* input ``image``: float32 [N, 3, S, S], RGB 0..255 (normalisation is in the graph);
* outputs ``rects`` float32 [N, K, 5] (network-input pixels, ``grasp.geometry``
  convention: cx, cy, w, h, theta) and ``scores`` float32 [N, K] in [0, 1];
* ``metadata_props``: model_name, model_version, input_size, object_scale,
  mean, std, anchors, config, val_accuracy, train_config, checkpoint, symmetries
  (the service needs :data:`REQUIRED_METADATA`).

Execution providers (:class:`Placement`): ``cpu``, ``cuda`` and ``tensorrt`` (the last two need the
``gpu`` extra, ``onnxruntime-gpu``).  Fallback rules, the same everywhere:

* a provider that onnxruntime does not offer fails at once (:class:`ProviderError`, before
  any session is built), and so does a session that onnxruntime silently built on a
  different first provider (e.g. CUDA libraries missing): never a quiet CPU service;
* within a session, operators the chosen provider cannot run go to the next provider in
  the list (onnxruntime's own node-level fallback): TensorRT -> CUDA -> CPU, CUDA -> CPU;
* precision ``fp16``: TensorRT builds fp16 engines (``trt_fp16_enable``) from the fp32
  graph; on CUDA and CPU the graph is converted to fp16 with fp32 inputs and outputs
  (:func:`to_fp16`, needs the ``onnx`` package); on the CPU that is for parity checks, not speed.

numpy and onnxruntime only (onnxruntime imported when a session is opened): no torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

INPUT_NAME = "image"
OPSET = 17  # the ONNX opset of every graph the project writes (exports, the stand-in models, a teacher)
OUTPUT_NAMES = ("rects", "scores")
REQUIRED_METADATA = ("model_name", "input_size", "object_scale")
# JSON list of the input symmetries (grasp.models.symmetry) that the graph averages over, [""]: none; written for
# grasp nets and the tool detector alike (files exported before it lack it: read them as [""])
SYMMETRIES_KEY = "symmetries"
METADATA_KEYS = ("model_name", "model_version", "input_size", "object_scale", "mean", "std", "anchors", "config",
                 "val_accuracy", "train_config", "checkpoint", SYMMETRIES_KEY)

# settings name -> onnxruntime provider, and the providers tried after it (node-level fallback)
PROVIDERS = {"cpu": "CPUExecutionProvider", "cuda": "CUDAExecutionProvider",
             "tensorrt": "TensorrtExecutionProvider"}
FALLBACK = {"cpu": (), "cuda": ("cpu",), "tensorrt": ("cuda", "cpu")}
PRECISIONS = ("fp32", "fp16")
GPU_EXTRA_HINT = "install the gpu extra (pip install '.[gpu]', onnxruntime-gpu) on a host with an NVIDIA driver"
TRT_MAX_WORKSPACE_BYTES = 4 * 1024**3


class ProviderError(ValueError):
    """The requested execution provider cannot be used here (a configuration error, found at start)."""


@dataclass(frozen=True)
class Placement:
    """Where and how a model runs: provider (``cpu``, ``cuda``, ``tensorrt``), GPU ordinal, precision."""

    provider: str = "cpu"
    device_id: int = 0
    precision: str = "fp32"
    trt_cache_dir: Path | None = None  # TensorRT engine cache (builds take seconds to minutes)

    def __post_init__(self) -> None:
        if self.provider not in PROVIDERS:
            raise ProviderError(f"unknown provider {self.provider!r}; choose from {sorted(PROVIDERS)}")
        if self.precision not in PRECISIONS:
            raise ProviderError(f"unknown precision {self.precision!r}; choose from {list(PRECISIONS)}")

    @property
    def device(self) -> str:
        """``cpu`` or ``cuda:N``."""
        return "cpu" if self.provider == "cpu" else f"cuda:{self.device_id}"

    @property
    def ort_provider(self) -> str:
        return PROVIDERS[self.provider]

    @property
    def converts_to_fp16(self) -> bool:
        """Whether the graph itself is converted (TensorRT takes fp16 as a build flag instead)."""
        return self.precision == "fp16" and self.provider != "tensorrt"

    def describe(self) -> dict[str, str]:
        """provider / device / precision, as logged, shown in ``/v2/models/{name}`` and in ``grasp_model_info``."""
        return {"provider": self.provider, "device": self.device, "precision": self.precision}

    def providers(self, max_batch: int = 1, input_size: int | None = None,
                  input_name: str = INPUT_NAME) -> list[tuple[str, dict[str, Any]]]:
        """onnxruntime's ``providers`` argument: the chosen one with its options, then its fallbacks
        (``max_batch``, ``input_size`` and ``input_name`` give TensorRT its optimisation profile)."""
        out = []
        for name in (self.provider, *FALLBACK[self.provider]):
            opts: dict[str, Any] = {}
            if name == "cuda":
                opts = {"device_id": self.device_id, "arena_extend_strategy": "kSameAsRequested"}
            elif name == "tensorrt":
                opts = {"device_id": self.device_id, "trt_fp16_enable": self.precision == "fp16",
                        "trt_max_workspace_size": TRT_MAX_WORKSPACE_BYTES}
                if self.trt_cache_dir is not None:
                    opts.update(trt_engine_cache_enable=True, trt_engine_cache_path=str(self.trt_cache_dir),
                                trt_timing_cache_enable=True, trt_timing_cache_path=str(self.trt_cache_dir))
                if input_size:  # one engine for every batch size the service runs, built once
                    shape = f"{input_name}:{{}}x3x{input_size}x{input_size}"
                    opts.update(trt_profile_min_shapes=shape.format(1),
                                trt_profile_opt_shapes=shape.format(max_batch),
                                trt_profile_max_shapes=shape.format(max_batch))
            out.append((PROVIDERS[name], opts))
        return out


CPU = Placement()


def available_providers() -> list[str]:
    """What this onnxruntime build offers (``CPUExecutionProvider`` always)."""
    import onnxruntime as ort

    return list(ort.get_available_providers())


def check_available(placement: Placement) -> None:
    """:class:`ProviderError` naming what is there when ``placement``'s provider is not offered."""
    have = available_providers()
    if placement.ort_provider not in have:
        raise ProviderError(
            f"execution provider {placement.provider!r} ({placement.ort_provider}) is not available in this "
            f"onnxruntime build, which offers {have}; {GPU_EXTRA_HINT}, or set provider=cpu")
    if placement.converts_to_fp16:
        try:
            import onnx  # noqa: F401
            from onnxruntime.transformers import float16  # noqa: F401
        except ImportError as e:
            raise ProviderError(f"precision fp16 on {placement.provider} converts the graph, which needs the onnx "
                                f"package ({e}); {GPU_EXTRA_HINT}") from None


def session_options(intra_op_threads: int = 0, spinning: bool = False):
    """onnxruntime options: ``intra_op_threads`` threads (0: onnxruntime's choice), one inter-op thread,
    sequential execution, all graph optimisations, thread spinning off unless asked for."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    if intra_op_threads:
        so.intra_op_num_threads = intra_op_threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    if not spinning:  # spinning threads steal the cores other sessions need (measured: 3.1 vs 5.5 img/s)
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        so.add_session_config_entry("session.inter_op.allow_spinning", "0")
    return so


def to_fp16(path: str | Path) -> bytes:
    """The model at ``path`` with its weights and arithmetic in fp16 and its inputs/outputs still fp32."""
    import onnx
    from onnxruntime.transformers.float16 import convert_float_to_float16

    return convert_float_to_float16(onnx.load(str(path)), keep_io_types=True).SerializeToString()


def open_session(path: str | Path, placement: Placement = CPU, intra_op_threads: int = 0, max_batch: int = 1,
                 input_size: int | None = None, spinning: bool = False, input_name: str = INPUT_NAME):
    """An ``InferenceSession`` on ``path`` placed as asked; :class:`ProviderError` when it cannot be.

    ``max_batch``, ``input_size`` and ``input_name`` (an object detector's may differ) give TensorRT its
    optimisation profile (ignored elsewhere; for TensorRT without ``input_size`` it is read from the
    model's metadata).
    """
    import onnxruntime as ort

    check_available(placement)
    if placement.provider == "tensorrt" and input_size is None:
        meta = ort.InferenceSession(str(path), providers=[PROVIDERS["cpu"]]).get_modelmeta().custom_metadata_map
        input_size = int(meta.get("input_size", 0)) or None
    model: str | bytes = to_fp16(path) if placement.converts_to_fp16 else str(path)
    try:
        sess = ort.InferenceSession(model, session_options(intra_op_threads, spinning),
                                    providers=placement.providers(max_batch, input_size, input_name))
    except RuntimeError as e:  # onnxruntime's errors; on a GPU typically the driver or a library
        if placement.provider == "cpu":
            raise
        raise ProviderError(f"onnxruntime could not build a session of {path} on {placement.ort_provider} "
                            f"({placement.device}): {e}") from e
    got = sess.get_providers()
    if not got or got[0] != placement.ort_provider:
        raise ProviderError(f"onnxruntime built the session of {path} on {got}, not {placement.ort_provider} "
                            f"(its libraries failed to load; see onnxruntime's log); {GPU_EXTRA_HINT}")
    return sess


class BoundRunner:
    """Runs one session through I/O binding: each batch is copied into an input buffer on the provider's
    device, allocated once per batch size and reused, and the outputs are written to host memory.
    Not thread-safe: one per session and thread."""

    def __init__(self, session, placement: Placement, input_name: str, output_names: list[str]) -> None:
        self._session = session
        self._binding = session.io_binding()
        self._device = "cpu" if placement.provider == "cpu" else "cuda"
        self._device_id = 0 if placement.provider == "cpu" else placement.device_id
        self._input_name, self._output_names = input_name, list(output_names)
        self._inputs: dict[tuple[int, ...], Any] = {}  # shape -> OrtValue on the device

    def run(self, x: np.ndarray) -> list[np.ndarray]:
        """The outputs (host numpy arrays, in ``output_names`` order) for the float32 batch ``x``."""
        import onnxruntime as ort

        x = np.ascontiguousarray(x, dtype=np.float32)
        value = self._inputs.get(x.shape)
        if value is None:
            value = ort.OrtValue.ortvalue_from_shape_and_type(x.shape, np.float32, self._device, self._device_id)
            self._inputs[x.shape] = value
        value.update_inplace(x)  # one host-to-device copy
        b = self._binding
        b.clear_binding_inputs()
        b.clear_binding_outputs()
        b.bind_ortvalue_input(self._input_name, value)
        for name in self._output_names:
            b.bind_output(name, "cpu")
        self._session.run_with_iobinding(b)
        return b.copy_outputs_to_cpu()
