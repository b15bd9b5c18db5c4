"""The grounding backend's GPU speed levers, each an option of ``GdinoSam2Options``.

Estimated from public figures, the defaults take 60-100 ms a 640 x 480 frame on an H100, about
80 % of it GroundingDINO; the target is 40 ms for 4 phrases. The levers (``navpatch bench
grounding --sweep`` times each, ``deploy/gpu_check.sh`` runs that sweep on a GPU):

* ``detector_tf32``: TF32 tensor-core matmuls and convolutions for the float32 detector, switched
  on around its forward pass only (``tf32``); a no-op off cuda. (``detector_dtype: bfloat16`` is
  the other precision lever.)
* ``detector_preprocess: torch``: resize, rescale and normalise as torch ops on the device
  (``torch_pixels``) instead of the PIL processor on the CPU; the same pixel values as the
  processor to one uint8 level (PIL resizes 8-bit images with its own fixed-point rounding).
* ``detector_shortest_edge``: the detector's input size (480, 600; None: the processor's own 800).
* ``segmenter_concurrent``: SAM's image encoder runs beside the detector (``Beside``): the image
  embedding does not depend on the boxes. On cuda on its own stream, from a worker thread (so its
  kernels are queued while the detector's host code runs); on cpu the same worker thread, which
  only competes for the same cores.
* ``compile``: ``torch.compile`` of the detector and of SAM's image encoder (``compile_models``);
  the first frames of each new input shape (image size, prompt length) pay the compilation.
"""

from __future__ import annotations

import contextlib
import logging
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from transformers.image_transforms import get_size_with_aspect_ratio

log = logging.getLogger(__name__)


@contextlib.contextmanager
def tf32(enabled: bool, device: torch.device):
    """TF32 for float32 matmuls and convolutions inside the block (cuda only), then as before."""
    if not enabled or device.type != "cuda":
        yield
        return
    matmul, conv = torch.backends.cuda.matmul, torch.backends.cudnn.conv
    before = (matmul.fp32_precision, conv.fp32_precision)
    matmul.fp32_precision = conv.fp32_precision = "tf32"
    try:
        yield
    finally:
        matmul.fp32_precision, conv.fp32_precision = before


def detector_size(own: Any, shortest_edge: int | None) -> dict[str, int]:
    """The detector processor's resize target; a new shortest edge scales the longest in step
    (the hub's 800 / 1333 becomes 600 / 1000, 480 / 800)."""
    short, long = int(own.shortest_edge), int(own.longest_edge)
    if shortest_edge is None or shortest_edge == short:
        return {"shortest_edge": short, "longest_edge": long}
    return {"shortest_edge": shortest_edge, "longest_edge": round(long * shortest_edge / short)}


class TorchPixels:
    """GroundingDINO's image preprocessing as torch ops on ``device``: the PIL processor's
    resize (bilinear, antialiased when shrinking, rounded to 8 bits as PIL's is), rescale and
    normalisation, with a pixel mask of ones (one image: no padding)."""

    def __init__(self, image_processor: Any, size: dict[str, int], device: torch.device):
        self.size, self.device = size, device
        shape = (1, 3, 1, 1)
        self.mean = torch.tensor(image_processor.image_mean, device=device).view(shape)
        self.std = torch.tensor(image_processor.image_std, device=device).view(shape)
        self.rescale = float(image_processor.rescale_factor)

    def __call__(self, image: np.ndarray, dtype: torch.dtype) -> dict[str, torch.Tensor]:
        h, w = image.shape[:2]
        oh, ow = get_size_with_aspect_ratio(
            (h, w), self.size["shortest_edge"], self.size["longest_edge"]
        )
        px = torch.from_numpy(np.require(image, requirements=["C", "W"])).to(self.device)
        px = px.permute(2, 0, 1)[None].float()
        if (oh, ow) != (h, w):
            px = F.interpolate(
                px, size=(oh, ow), mode="bilinear", align_corners=False, antialias=True
            )
            px = px.round_().clamp_(0, 255)
        px = (px * self.rescale - self.mean) / self.std
        mask = torch.ones((1, oh, ow), dtype=torch.long, device=self.device)
        return {"pixel_values": px.to(dtype).contiguous(), "pixel_mask": mask}


class Beside:
    """Runs one function call beside the caller's work: a worker thread, on cuda with its own
    stream; ``result`` makes the caller's stream wait for it."""

    def __init__(self, device: torch.device):
        self.device = device
        self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sam-embed")
        self.stream = torch.cuda.Stream(device) if device.type == "cuda" else None

    @property
    def mode(self) -> str:
        return "cuda stream" if self.stream is not None else "cpu thread"

    def submit(self, fn, *args) -> Future:
        return self.pool.submit(self._run, fn, *args)

    def _run(self, fn, *args):
        if self.stream is None:
            return fn(*args), None
        with torch.cuda.stream(self.stream):
            out = fn(*args)
            done = torch.cuda.Event()
            done.record(self.stream)
        return out, done

    def result(self, pending: Future):
        """The call's result, usable on the caller's current stream."""
        out, done = pending.result()
        if done is not None:
            current = torch.cuda.current_stream(self.device)
            current.wait_event(done)
            for t in out:  # made on the side stream, freed after use on this one
                t.record_stream(current)
        return out

    def close(self) -> None:
        self.pool.shutdown(wait=True)


def compile_models(detector: torch.nn.Module, segmenter: Any, backend: str) -> list[str]:
    """``torch.compile`` the detector and SAM's image encoder in place; what was compiled."""
    detector.compile(backend=backend)
    segmenter.vision_encoder.compile(backend=backend)
    log.info("torch.compile (%s): detector, segmenter image encoder", backend)
    return ["detector", "segmenter.vision_encoder"]
