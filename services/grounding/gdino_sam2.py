"""The real grounding backend: GroundingDINO finds the phrases, SAM 2.1 segments each box.

Picked in configuration as ``grounding.backend: gdino_sam2`` with ``backend_options`` from
``GdinoSam2Options`` (model folders, device, precision, thresholds). Per frame, as in the paper:

1. all active phrases go into one prompt, one detector forward pass;
2. each box is mapped back to its proposal by the phrase's token span (``phrases``), thresholded,
   de-duplicated and capped;
3. the segmenter embeds the image once and decodes every box of the frame in one batch;
4. every box becomes its own ``Detection`` with a full-image mask, inheriting its proposal's
   category, action, mode and extent. Boxes whose mask came out empty are dropped (no pixel means
   no 3D support downstream) and counted in ``dropped``.

Any image size is taken (masks come back at that size); a frame too small or too elongated for
the detector (``min_image_side_px``, ``max_aspect_ratio``) is refused with ``ValueError``, which
the node counts as a rejected frame.

torch and transformers are imported when the backend is constructed, not when this module is, so
registering it costs the other services nothing. Models load once, from local folders only, and
are warmed up with one dummy forward each; ``last_timings_ms`` and ``last_boxes`` tell the
benchmark how a frame's time splits between detector and segmenter, and how many boxes it had.

The GPU speed levers (TF32, device-side preprocessing, the detector's input size, SAM's image
encoder beside the detector, ``torch.compile``) are options, all off by default; ``hf_speed``
says what each does, ``describe()["speed"]`` what it does on this device. With
``segmenter_concurrent`` the image is embedded while the detector runs, so the segmenter's time
is what is left after the detector: waiting for the embedding, then the decode.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np

from navpatch.shared.messages import Detection, Proposal, RgbImage
from navpatch.shared.schemas import Action

from .backend import GroundingBackend, register_grounding_backend
from .gdino_sam2_config import GdinoSam2Options
from .phrases import (
    Assignment,
    CategoryRule,
    assign_boxes,
    boxes_to_pixels,
    build_prompt,
    category_tokens,
    normalize_phrase,
    select_boxes,
    token_spans,
)


@register_grounding_backend("gdino_sam2", GdinoSam2Options)
class GdinoSam2Backend(GroundingBackend):
    """GroundingDINO + SAM 2.1 through transformers, on cpu or cuda."""

    def __init__(self, options: GdinoSam2Options | None = None, **kw: Any):
        self.options = options if options is not None else GdinoSam2Options(**kw)
        detector_path, segmenter_path = self.options.model_paths()  # fails before torch loads
        from . import hf_models  # torch and transformers load here, for this backend only

        opt = self.options
        self.device = hf_models.resolve_device(opt.device)
        self.device_name = hf_models.device_name(self.device)
        det_dtype = hf_models.resolve_dtype(opt.detector_dtype, self.device)
        seg_dtype = hf_models.resolve_dtype(opt.segmenter_dtype, self.device)
        self.detector = hf_models.Detector(
            detector_path,
            self.device,
            det_dtype,
            opt.detector_preprocess,
            opt.detector_shortest_edge,
            opt.detector_tf32,
        )
        self.segmenter = hf_models.Segmenter(
            segmenter_path, self.device, seg_dtype, opt.mask_threshold
        )
        self.speed = self._speed_levers(hf_models.hf_speed)
        self.dtypes = {"detector": str(det_dtype), "segmenter": str(seg_dtype)}
        self.dtypes = {k: v.removeprefix("torch.") for k, v in self.dtypes.items()}
        self.dropped: Counter[str] = Counter()
        self.last_timings_ms = {"detector": 0.0, "segmenter": 0.0}
        self.last_boxes = 0
        if opt.warmup:
            self.warm_up()

    def _speed_levers(self, hf_speed) -> dict[str, Any]:
        """Set up the speed levers the options ask for; what each does here, for ``describe``."""
        opt, cuda = self.options, self.device.type == "cuda"
        self.beside = hf_speed.Beside(self.device) if opt.segmenter_concurrent else None
        compiled = []
        if opt.compile:
            compiled = hf_speed.compile_models(
                self.detector.model, self.segmenter.model, opt.compile_backend
            )
        return {
            "detector_tf32": ("on" if cuda else "no-op on cpu") if opt.detector_tf32 else "off",
            "detector_preprocess": opt.detector_preprocess,
            "detector_size": dict(self.detector.size),
            "segmenter_concurrent": self.beside.mode if self.beside else "off",
            "compiled": [f"{m} ({opt.compile_backend})" for m in compiled],
        }

    @classmethod
    def from_options(cls, **options: Any) -> GdinoSam2Backend:
        """Construction from configuration (``grounding.backend_options``)."""
        return cls(GdinoSam2Options(**options))

    def warm_up(self) -> None:
        """One dummy forward of each model, so the first real frame pays no start-up cost."""
        h, w = self.options.warmup_image_hw
        image = np.zeros((h, w, 3), dtype=np.uint8)
        self.detector(image, build_prompt(["object"])[0])
        box = np.array([[w * 0.25, h * 0.25, w * 0.75, h * 0.75]])
        self.segmenter.decode(self.segmenter.embed(image), box, h, w)

    def detect(self, image: RgbImage, proposals: Sequence[Proposal]) -> list[Detection]:
        self.last_timings_ms = {"detector": 0.0, "segmenter": 0.0}
        self.last_boxes = 0
        phrases, owners = self.phrases(proposals)
        if not phrases:
            return []
        pixels = image.image
        self.options.check_image(pixels.shape[1], pixels.shape[0])
        t0 = time.perf_counter()
        pending = self.beside.submit(self.segmenter.embed, pixels) if self.beside else None
        found, boxes = self.find_boxes(pixels, phrases, owners)
        t1 = time.perf_counter()
        self.last_timings_ms["detector"] = (t1 - t0) * 1e3
        self.last_boxes = len(found)
        embedding = self.beside.result(pending) if pending is not None else None
        if len(found) == 0:
            return []
        masks = self.segment(pixels, boxes, embedding)
        self.last_timings_ms["segmenter"] = (time.perf_counter() - t1) * 1e3
        detections = []
        for k, box, mask, score in zip(found.phrase, boxes, masks, found.score, strict=True):
            if not mask.any():
                self.dropped["empty_mask"] += 1
                continue
            p = owners[int(k)]
            box = tuple(float(v) for v in box)
            detections.append(Detection.of(p, mask, float(np.clip(score, 0.0, 1.0)), box=box))
        return detections

    @staticmethod
    def phrases(proposals: Sequence[Proposal]) -> tuple[list[str], list[Proposal]]:
        """The prompt's distinct phrases and, for each, the first proposal that names it."""
        phrases: list[str] = []
        owners: list[Proposal] = []
        for p in proposals:
            text = normalize_phrase(p.phrase)
            if text and text not in phrases:
                phrases.append(text)
                owners.append(p)
        return phrases, owners

    def find_boxes(
        self, pixels: np.ndarray, phrases: list[str], owners: Sequence[Proposal] | None = None
    ) -> tuple[Assignment, np.ndarray]:
        """Detector pass on one prompt; kept boxes (best first) with their phrase indices.

        ``owners[j]`` is the proposal of ``phrases[j]``: a REMOVE's boxes are held to its
        category's own tokens (``CategoryRule``). No phrase, no prompt: an empty answer without a
        forward pass."""
        if not phrases:
            none = np.zeros(0, dtype=np.int64)
            return Assignment(none, none, np.zeros(0)), np.zeros((0, 4))
        opt = self.options
        prompt, ranges = build_prompt(phrases)
        out = self.detector(pixels, prompt)
        n_tokens = out.probs.shape[1]
        spans = token_spans(out.offsets, out.special, ranges, n_tokens=n_tokens)
        rules = [
            CategoryRule(
                category_tokens(out.offsets, out.special, text, a, p.category, n_tokens),
                opt.remove_box_threshold,
                opt.remove_text_threshold,
            )
            if p.action is Action.REMOVE
            else None
            for text, (a, _), p in zip(phrases, ranges, owners or (), strict=False)
        ]
        found = assign_boxes(
            out.probs, spans, opt.box_threshold, opt.text_threshold, opt.phrase_score, rules
        )
        h, w = pixels.shape[:2]
        return select_boxes(found, boxes_to_pixels(out.boxes, w, h), opt.nms_iou, opt.max_boxes)

    def segment(
        self, pixels: np.ndarray, boxes_px: np.ndarray, embedding: list | None = None
    ) -> np.ndarray:
        """(N, H, W) masks of N pixel boxes: one image embedding (``embedding`` when it was
        computed beside the detector), one decoder batch."""
        h, w = pixels.shape[:2]
        if embedding is None:
            embedding = self.segmenter.embed(pixels)
        return self.segmenter.decode(embedding, boxes_px, h, w)

    def describe(self) -> dict[str, Any]:
        """What runs where, for logs and benchmark results."""
        return {
            "backend": self.name,
            "device": str(self.device),
            "device_name": self.device_name,
            "dtype": dict(self.dtypes),
            "speed": dict(self.speed),
            "options": self.options.model_dump(mode="json"),
        }

    def close(self) -> None:
        """Drop the models (frees GPU memory when nothing else holds them)."""
        if self.beside is not None:
            self.beside.close()
        self.detector = None
        self.segmenter = None
