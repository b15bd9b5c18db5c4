"""Options of the ``gdino_sam2`` grounding backend (GroundingDINO + SAM 2.1 through transformers).

Given as ``grounding.backend_options`` in the configuration, for example::

    grounding:
      backend: gdino_sam2
      backend_options:
        model_dir: /models          # holds grounding-dino-tiny/ and sam2.1-hiera-tiny/
        device: cuda

Weights are read from local folders only, never downloaded at run time; the hub ids are recorded
here for the user who fetches them beforehand (see ``download_hint``). Thresholds and the caps are
ours (SPEC leaves them open); see ``phrases`` for what each one decides.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

Dtype = Literal["float32", "float16", "bfloat16"]


class GdinoSam2Options(BaseModel):
    model_config = ConfigDict(extra="forbid")

    model_dir: Path | None = Field(
        None, description="folder holding both model folders (relative paths resolve here)"
    )
    detector_path: str = Field(
        "grounding-dino-tiny", description="GroundingDINO folder, absolute or under model_dir"
    )
    segmenter_path: str = Field(
        "sam2.1-hiera-tiny", description="SAM 2.1 folder, absolute or under model_dir"
    )
    detector_hub_id: str = Field(
        "IDEA-Research/grounding-dino-tiny", description="where the user downloads the detector"
    )
    segmenter_hub_id: str = Field(
        "facebook/sam2.1-hiera-tiny", description="where the user downloads the segmenter"
    )
    device: str = Field("auto", description="auto (cuda when available), cpu, cuda, cuda:N")
    detector_dtype: Dtype = Field(
        "float32", description="GroundingDINO stays fp32 by default (half not validated)"
    )
    segmenter_dtype: Dtype | Literal["auto"] = Field(
        "auto", description="auto: bfloat16 on cuda, float32 on cpu"
    )
    box_threshold: float = Field(
        0.35, ge=0, le=1, description="best token probability in the box's phrase span"
    )
    text_threshold: float = Field(
        0.25,
        ge=0,
        le=1,
        description="some token of the box's phrase span must exceed it (per token, as "
        "GroundingDINO applies it)",
    )
    phrase_score: Literal["mean", "max"] = Field(
        "mean", description="how a phrase span's token probabilities combine to pick the phrase"
    )
    remove_box_threshold: float = Field(
        0.45,
        ge=0,
        le=1,
        description="ours: a REMOVE box's best probability over its category's own tokens must "
        "exceed this (a false REMOVE clears an obstacle, so it is held higher than box_threshold)",
    )
    remove_text_threshold: float = Field(
        0.35,
        ge=0,
        le=1,
        description="ours: every category word of a REMOVE phrase needs a token above this",
    )
    nms_iou: float = Field(
        0.8, gt=0, le=1, description="same-phrase boxes above this IoU are duplicates; 1: off"
    )
    max_boxes: int = Field(32, ge=1, description="cap on boxes per frame (segmenter batch)")
    mask_threshold: float = Field(0.0, description="SAM mask logit threshold")
    min_image_side_px: int = Field(
        32, ge=1, description="ours: frames with a shorter side are refused (ValueError)"
    )
    max_aspect_ratio: float = Field(
        4.0,
        ge=1,
        description="ours: longer/shorter side above this is refused; the detector's resize then "
        "leaves the short side too few feature cells for its queries (cameras are 4:3 to 16:9)",
    )
    warmup: bool = Field(True, description="one dummy forward of each model at start")
    warmup_image_hw: tuple[int, int] = Field((480, 640), description="warm-up image (h, w) px")
    # GPU speed levers (``hf_speed``); each is off by default and harmless on cpu
    detector_tf32: bool = Field(
        False, description="TF32 matmuls/convolutions in the float32 detector (cuda; cpu: no-op)"
    )
    detector_preprocess: Literal["processor", "torch"] = Field(
        "processor",
        description="processor: transformers' PIL processor on the cpu; torch: the same resize "
        "and normalisation as torch ops on the device",
    )
    detector_shortest_edge: int | None = Field(
        None, ge=32, description="the detector's input shortest edge (null: the processor's, 800)"
    )
    segmenter_concurrent: bool = Field(
        False,
        description="SAM's image encoder runs beside the detector (cuda: its own stream; cpu: "
        "a worker thread)",
    )
    compile: bool = Field(False, description="torch.compile the detector and SAM's image encoder")
    compile_backend: str = Field("inductor", description="torch.compile backend")

    @model_validator(mode="after")
    def _remove_is_stricter(self):
        if self.remove_box_threshold < self.box_threshold:
            raise ValueError(
                f"remove_box_threshold {self.remove_box_threshold} is below box_threshold "
                f"{self.box_threshold}: a REMOVE must need at least the evidence of any box"
            )
        if self.remove_text_threshold < self.text_threshold:
            raise ValueError(
                f"remove_text_threshold {self.remove_text_threshold} is below text_threshold "
                f"{self.text_threshold}"
            )
        return self

    def check_image(self, width: int, height: int) -> None:
        """Refuse, with ``ValueError``, a frame too small or too elongated to ground."""
        short, long = sorted((width, height))
        if short < self.min_image_side_px:
            raise ValueError(
                f"image {width}x{height}: shorter side under {self.min_image_side_px} px"
            )
        if long > self.max_aspect_ratio * short:
            raise ValueError(f"image {width}x{height}: aspect ratio over {self.max_aspect_ratio:g}")

    def model_paths(self) -> tuple[Path, Path]:
        """The detector's and the segmenter's folders; a clear error when one is missing."""
        return (
            self._resolve(self.detector_path, self.detector_hub_id, "detector_path"),
            self._resolve(self.segmenter_path, self.segmenter_hub_id, "segmenter_path"),
        )

    def _resolve(self, path: str, hub_id: str, key: str) -> Path:
        p = Path(path).expanduser()
        if not p.is_absolute():
            if self.model_dir is None:
                raise FileNotFoundError(
                    f"grounding backend gdino_sam2: {key} {path!r} is relative and no model_dir "
                    f"is set; {download_hint(hub_id, '<model_dir>/' + path)}"
                )
            p = self.model_dir.expanduser() / p
        if not (p / "config.json").is_file():
            raise FileNotFoundError(
                f"grounding backend gdino_sam2: no model at {p} (no config.json); "
                f"{download_hint(hub_id, str(p))}"
            )
        return p


def download_hint(hub_id: str, target: str) -> str:
    """The command a user runs once, with network, to put ``hub_id`` at ``target``."""
    return f"download it first: hf download {hub_id} --local-dir {target}"
