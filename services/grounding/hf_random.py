"""The real GroundingDINO-tiny and SAM 2.1 hiera-tiny architectures at random weights, on disk.

Where no weights can be had (a GPU machine without network), ``navpatch bench grounding
--random-weights`` still times the real models: this module builds them from their configs and
writes each to a folder laid out as the hub's, which the backend then loads through its normal
local-folder path (``hf_models``), so loading, preprocessing and both forward passes are the ones
a downloaded model runs. Compute per frame depends on the architecture, the image size and the
prompt's token count, not on the weights' values; what random weights change is how many boxes the
detector keeps, which sets the segmenter's batch (the benchmark therefore also times the
segmenter on a fixed number of boxes, and reports boxes per frame).

The tokenizer is built here too, with no download: a WordPiece vocabulary of BERT's real size
(30522) with BERT's special-token ids (GroundingDINO looks them up by id), every word of the
benchmark's phrases as one token, and single letters for any other word. The model only sees
token ids and their count; the benchmark's words are single tokens in bert-base-uncased too, so
its prompts have the same length as with the real tokenizer.

The config values are written out below, each dict naming what it mirrors; they equal
transformers' ``GroundingDinoConfig`` / ``Sam2Config`` defaults (whose docstrings name the same two
checkpoints) and are spelled out so that a change of those defaults cannot change the benchmark.
"""

from __future__ import annotations

import json
import string
from pathlib import Path
from typing import Any

from .hf_tiny import WORDS, bert_vocab, save_detector, save_segmenter

SWIN_TINY: dict[str, Any] = {
    # Swin-T, GroundingDINO-tiny's backbone ("swin_T_224_1k" in IDEA-Research's GroundingDINO
    # SwinT_OGC config; transformers' SwinConfig defaults). Stages 2-4 feed the detector.
    "model_type": "swin",
    "image_size": 224,
    "patch_size": 4,
    "embed_dim": 96,
    "depths": [2, 2, 6, 2],
    "num_heads": [3, 6, 12, 24],
    "window_size": 7,
    "mlp_ratio": 4.0,
    "out_indices": [2, 3, 4],
}
BERT_BASE: dict[str, Any] = {
    # bert-base-uncased, GroundingDINO's text encoder (transformers' BertConfig defaults).
    "model_type": "bert",
    "vocab_size": 30522,
    "hidden_size": 768,
    "num_hidden_layers": 12,
    "num_attention_heads": 12,
    "intermediate_size": 3072,
    "max_position_embeddings": 512,
    "type_vocab_size": 2,
}
GROUNDING_DINO_TINY: dict[str, Any] = {
    # IDEA-Research/grounding-dino-tiny's config.json (GroundingDINO_SwinT_OGC: 900 queries,
    # 6 + 6 deformable layers of width 256, 4 feature levels, two-stage, text length 256).
    "d_model": 256,
    "num_queries": 900,
    "encoder_layers": 6,
    "decoder_layers": 6,
    "encoder_ffn_dim": 2048,
    "decoder_ffn_dim": 2048,
    "encoder_attention_heads": 8,
    "decoder_attention_heads": 8,
    "num_feature_levels": 4,
    "encoder_n_points": 4,
    "decoder_n_points": 4,
    "two_stage": True,
    "max_text_len": 256,
    "decoder_bbox_embed_share": True,
    "two_stage_bbox_embed_share": False,
}
GROUNDING_DINO_SIZE = {"shortest_edge": 800, "longest_edge": 1333}
"""The hub processor's resize: 640 x 480 becomes 1067 x 800 before the backbone."""

HIERA_TINY: dict[str, Any] = {
    # facebook/sam2.1-hiera-tiny's image encoder (sam2.1_hiera_t.yaml). Where tiny differs from
    # small / base-plus / large: 12 blocks (1, 2, 7, 2) against 16 / 24 / 48, global attention
    # in blocks 5, 7, 9, width 96 (base-plus 112, large 144), background window 7 x 7 (base-plus
    # and large 14 x 14). transformers' Sam2HieraDetConfig defaults are these.
    "model_type": "sam2_hiera_det_model",
    "hidden_size": 96,
    "num_attention_heads": 1,
    "image_size": [1024, 1024],
    "blocks_per_stage": [1, 2, 7, 2],
    "embed_dim_per_stage": [96, 192, 384, 768],
    "num_attention_heads_per_stage": [1, 2, 4, 8],
    "window_size_per_stage": [8, 4, 14, 7],
    "global_attention_blocks": [5, 7, 9],
    "window_positional_embedding_background_size": [7, 7],
}
SAM21_TINY_VISION: dict[str, Any] = {
    # SAM 2.1's FPN neck over Hiera-T's four stages (sam2.1_hiera_t.yaml), 1024 px input.
    "backbone_channel_list": [768, 384, 192, 96],
    "backbone_feature_sizes": [[256, 256], [128, 128], [64, 64]],
    "fpn_hidden_size": 256,
}
SAM21_PROMPT_ENCODER: dict[str, Any] = {"hidden_size": 256, "image_size": 1024, "patch_size": 16}
SAM21_MASK_DECODER: dict[str, Any] = {
    # SAM 2's two-way transformer mask decoder, the same in every SAM 2.1 size.
    "hidden_size": 256,
    "mlp_dim": 2048,
    "num_hidden_layers": 2,
    "num_attention_heads": 8,
    "iou_head_hidden_dim": 256,
}
SAM21_IMAGE_SIZE = 1024

MARKER = "navpatch_random_weights.json"
"""Written into each folder, so that results say the weights were random."""


def detector_config():
    """GroundingDINO-tiny's architecture (``GroundingDinoConfig``)."""
    from transformers import GroundingDinoConfig

    return GroundingDinoConfig(
        backbone_config=dict(SWIN_TINY), text_config=dict(BERT_BASE), **GROUNDING_DINO_TINY
    )


def segmenter_config():
    """SAM 2.1 hiera-tiny's image-model architecture (``Sam2Config``)."""
    from transformers import Sam2Config

    return Sam2Config(
        vision_config={"backbone_config": dict(HIERA_TINY), **SAM21_TINY_VISION},
        prompt_encoder_config=dict(SAM21_PROMPT_ENCODER),
        mask_decoder_config=dict(SAM21_MASK_DECODER),
    )


def full_vocab() -> dict[str, int]:
    """BERT's size and special ids; the benchmark's words whole, letters for any other word."""
    letters = tuple(string.ascii_lowercase)
    words = (*WORDS, *letters, *(f"##{c}" for c in letters))
    return bert_vocab(words, size=BERT_BASE["vocab_size"])


def parameter_counts() -> dict[str, int]:
    """Parameters of both models, built on the meta device (no memory, no init: instant)."""
    import torch
    from transformers import GroundingDinoForObjectDetection, Sam2Model

    with torch.device("meta"):
        models = {
            "detector": GroundingDinoForObjectDetection(detector_config()),
            "segmenter": Sam2Model(segmenter_config()),
        }
    return {k: sum(p.numel() for p in m.parameters()) for k, m in models.items()}


def write_random_models(
    root: Path,
    seed: int = 0,
    detector_name: str = "grounding-dino-tiny",
    segmenter_name: str = "sam2.1-hiera-tiny",
) -> Path:
    """Write ``root/detector_name`` and ``root/segmenter_name`` (float32, about 0.8 GB together,
    as the hub's folders are); returns ``root``."""
    import torch

    root = Path(root)
    torch.manual_seed(seed)
    save_detector(root / detector_name, detector_config(), full_vocab(), GROUNDING_DINO_SIZE)
    save_segmenter(root / segmenter_name, segmenter_config(), SAM21_IMAGE_SIZE)
    for name, mirrors in (
        (detector_name, "IDEA-Research/grounding-dino-tiny"),
        (segmenter_name, "facebook/sam2.1-hiera-tiny"),
    ):
        note = {"weights": "random", "seed": seed, "architecture_of": mirrors}
        (root / name / MARKER).write_text(json.dumps(note, indent=2) + "\n")
    return root


def is_random(folder: Path) -> bool:
    """Whether ``folder`` was written by ``write_random_models``."""
    return (Path(folder) / MARKER).is_file()
