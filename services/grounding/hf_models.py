"""GroundingDINO and SAM 2.1 through transformers, each loaded once from a local folder.

This module imports torch and transformers at the top; only the ``gdino_sam2`` backend imports it,
when it is constructed, so no other service ever loads torch.

* ``Detector``: ``AutoProcessor`` + ``AutoModelForZeroShotObjectDetection``; one forward pass for
  one image and one prompt; returns every query's token probabilities and normalized box, plus
  the prompt's token offsets so that ``phrases`` can map boxes back to phrases.
* ``Segmenter``: ``Sam2Model``; ``embed`` runs the image encoder once per frame, ``decode`` runs
  the prompt encoder and mask decoder on all the frame's boxes in one batch (one mask per box,
  ``multimask_output=False``) and upsamples the masks to the full image. Preprocessing is done
  here, on the model's device, instead of by ``Sam2Processor``: its image processor needs
  torchvision, which does not import beside the CPU torch wheel (INTEROP). It does what that
  processor does: resize to the model's square input, rescale, ImageNet-normalize (mean and std
  from the folder's ``preprocessor_config.json`` when present), scale boxes to the input size, and
  bilinearly upsample the low-resolution mask logits to the image size before thresholding.
  Box coordinates stay float32 up to the prompt encoder's sine/cosine features even when the
  model runs in half precision (``float32_positions``): bfloat16 holds 8 significant bits, so a
  1024 px corner would move by up to 2 px and lose the prompt encoder's +0.5 pixel-centre shift.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image
from transformers import AutoModelForZeroShotObjectDetection, AutoProcessor, Sam2Model

from . import hf_speed

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
DTYPES = {"float32": torch.float32, "float16": torch.float16, "bfloat16": torch.bfloat16}


def resolve_device(name: str) -> torch.device:
    """``auto`` is cuda when a GPU is visible, else cpu; a cuda request without one fails."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise RuntimeError(f"device {name!r} requested but torch sees no CUDA device")
    return device


def resolve_dtype(name: str, device: torch.device) -> torch.dtype:
    """``auto``: bfloat16 on cuda (SAM 2's own inference precision), float32 elsewhere."""
    if name == "auto":
        return torch.bfloat16 if device.type == "cuda" else torch.float32
    return DTYPES[name]


def device_name(device: torch.device) -> str:
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    return "cpu"


@dataclass(frozen=True)
class DetectorOutput:
    """One forward pass: (Q, T) token probabilities, (Q, 4) normalized (cx, cy, w, h) boxes,
    and the prompt's (T', 2) token character offsets and special-token flags."""

    probs: np.ndarray
    boxes: np.ndarray
    offsets: np.ndarray
    special: np.ndarray


class Detector:
    """GroundingDINO: all phrases of a frame in one prompt, one forward pass.

    ``preprocess`` is ``processor`` (transformers' PIL processor, on the CPU) or ``torch`` (the
    same resize and normalisation as torch ops on the device, ``hf_speed.TorchPixels``);
    ``shortest_edge`` overrides the processor's resize (None: its own); ``tf32`` allows TF32
    around the forward pass on cuda."""

    def __init__(
        self,
        path: Path,
        device: torch.device,
        dtype: torch.dtype,
        preprocess: str = "processor",
        shortest_edge: int | None = None,
        tf32: bool = False,
    ):
        self.device, self.dtype, self.tf32 = device, dtype, tf32
        self.processor = AutoProcessor.from_pretrained(path, local_files_only=True)
        model = AutoModelForZeroShotObjectDetection.from_pretrained(
            path, local_files_only=True, dtype=dtype
        )
        self.model = model.to(device).eval()
        image_processor = self.processor.image_processor
        self.size = hf_speed.detector_size(image_processor.size, shortest_edge)
        self.own_size = shortest_edge is None
        self.pixels = None
        if preprocess == "torch":
            self.pixels = hf_speed.TorchPixels(image_processor, self.size, device)
        elif preprocess != "processor":
            raise ValueError(f"detector preprocess {preprocess!r}: processor or torch")

    @torch.inference_mode()
    def __call__(self, image: np.ndarray, prompt: str) -> DetectorOutput:
        if self.pixels is None:
            size = {} if self.own_size else {"size": dict(self.size)}
            inputs = self.processor(
                images=Image.fromarray(image), text=prompt, return_tensors="pt", **size
            )
        else:
            inputs = self.processor(text=prompt, return_tensors="pt")
        enc = self.processor.tokenizer(
            prompt, return_offsets_mapping=True, return_special_tokens_mask=True
        )
        if list(enc["input_ids"]) != inputs["input_ids"][0].tolist():
            raise RuntimeError("tokenizer and processor disagree on the prompt's tokens")
        feed = {k: v.to(self.device) for k, v in inputs.items()}
        if self.pixels is not None:
            feed.update(self.pixels(image, self.dtype))
        feed["pixel_values"] = feed["pixel_values"].to(self.dtype)
        with hf_speed.tf32(self.tf32, self.device):
            out = self.model(**feed)
        return DetectorOutput(
            probs=out.logits[0].float().sigmoid().cpu().numpy(),
            boxes=out.pred_boxes[0].float().cpu().numpy(),
            offsets=np.asarray(enc["offset_mapping"], dtype=np.int64).reshape(-1, 2),
            special=np.asarray(enc["special_tokens_mask"], dtype=bool),
        )


class Segmenter:
    """SAM 2.1: the image embedding once per frame, all boxes decoded in one batch."""

    def __init__(
        self, path: Path, device: torch.device, dtype: torch.dtype, mask_threshold: float = 0.0
    ):
        self.device, self.dtype = device, dtype
        self.mask_threshold = float(mask_threshold)
        model = Sam2Model.from_pretrained(path, local_files_only=True, dtype=torch.float32)
        positions = float32_positions(model, dtype)
        self.model = model.to(device=device, dtype=dtype).eval()
        positions()
        self.input_size = int(self.model.config.prompt_encoder_config.image_size)
        pre = _read_json(Path(path) / "preprocessor_config.json")
        shape = (1, 3, 1, 1)
        self.mean = torch.tensor(pre.get("image_mean", IMAGENET_MEAN), device=device).view(shape)
        self.std = torch.tensor(pre.get("image_std", IMAGENET_STD), device=device).view(shape)
        self.rescale = float(pre.get("rescale_factor", 1 / 255))

    @torch.inference_mode()
    def embed(self, image: np.ndarray) -> list[torch.Tensor]:
        """The image encoder's multi-scale embedding of one (H, W, 3) uint8 image."""
        px = torch.from_numpy(np.require(image, requirements=["C", "W"])).to(self.device)
        px = px.permute(2, 0, 1)[None].float() * self.rescale
        size = (self.input_size, self.input_size)
        px = F.interpolate(px, size=size, mode="bilinear", align_corners=False, antialias=True)
        px = ((px - self.mean) / self.std).to(self.dtype)
        return self.model.get_image_embeddings(px)

    @torch.inference_mode()
    def decode(
        self, embedding: list[torch.Tensor], boxes_px: np.ndarray, height: int, width: int
    ) -> np.ndarray:
        """(N, H, W) bool masks, one per (x0, y0, x1, y1) pixel box, in one decoder batch."""
        if len(boxes_px) == 0:
            return np.zeros((0, height, width), dtype=bool)
        scale = np.array([width, height, width, height], dtype=np.float64)
        boxes = np.asarray(boxes_px, dtype=np.float64) * (self.input_size / scale)
        boxes_t = torch.as_tensor(boxes[None], dtype=torch.float32, device=self.device)
        out = self.model(image_embeddings=embedding, input_boxes=boxes_t, multimask_output=False)
        low = out.pred_masks[0, :, :1].float()  # (N, 1, h, w) logits
        full = F.interpolate(low, size=(height, width), mode="bilinear", align_corners=False)
        return (full[:, 0] > self.mask_threshold).cpu().numpy()


def float32_positions(model: Sam2Model, dtype: torch.dtype):
    """Keep SAM's random-Fourier position encoders in float32 under a half-precision model.

    Call it on the float32 model before casting it to ``dtype``, and the returned function after:
    the box prompts' encoder (``prompt_encoder.shared_embedding``: pixel-centre shift, scaling to
    [-1, 1], projection, sine and cosine) and the image-wide grid's (``shared_image_embedding``)
    then compute in float32 from the checkpoint's float32 projection, and only their outputs are
    cast to ``dtype`` for the mask decoder. transformers casts the coordinates to the projection's
    dtype, so without this a bfloat16 model rounds every box corner to 8 significant bits.
    """
    modules = (model.prompt_encoder.shared_embedding, model.shared_image_embedding)
    kept = [m.positional_embedding.detach().clone().float() for m in modules]

    def restore() -> None:
        if dtype == torch.float32:
            return
        for m, weights in zip(modules, kept, strict=True):
            m.positional_embedding = weights.to(m.positional_embedding.device)
            m.register_forward_hook(lambda _m, _args, out: out.to(dtype))

    return restore


def _read_json(path: Path) -> dict:
    return json.loads(path.read_text()) if path.is_file() else {}
