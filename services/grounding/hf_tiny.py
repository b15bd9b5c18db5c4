"""Tiny random GroundingDINO and SAM 2.1 models, written to a folder like downloaded weights.

They run the real backend's code path (local-folder loading, processor, forward passes, mask
decoding) on the CPU in milliseconds, without any download: the tests and ``navpatch bench
grounding --tiny`` use them. Their outputs are random; only shapes and plumbing mean anything.

GroundingDINO finds its special tokens by id, so the vocabulary keeps BERT's: [PAD] 0, [UNK] 100,
[CLS] 101, [SEP] 102, [MASK] 103, "." 1012, "?" 1029 (INTEROP); words follow from 1030. SAM 2's
Hiera must not put a global-attention block first in a stage, hence blocks (1, 1, 2, 1) with the
global block the second of stage three.

``save_detector`` and ``save_segmenter`` write a folder from any config; ``hf_random`` uses them
for the real architectures at random weights.
"""

from __future__ import annotations

import json
from pathlib import Path

WORDS = (
    "a",
    "an",
    "the",
    "of",
    "on",
    "in",
    "with",
    "and",
    "orange",
    "traffic",
    "cone",
    "curtain",
    "hanging",
    "fabric",
    "black",
    "cable",
    "floor",
    "cardboard",
    "box",
    "foam",
    "board",
    "sign",
    "no",
    "entry",
    "plain",
    "chair",
    "door",
    "wall",
    "person",
    "mat",
    "yellow",
    "wet",
    "glass",
    "office",
)
"""Every word of the benchmark's and the tests' phrases, each one token (as in BERT's)."""


def bert_vocab(words: tuple[str, ...] = WORDS, size: int | None = None) -> dict[str, int]:
    """A BERT-compatible vocabulary: special tokens and the dot at BERT's ids, then ``words``,
    then filler tokens up to ``size`` (None: no filler)."""
    tokens = ["[PAD]", *(f"[unused{i}]" for i in range(1, 100)), "[UNK]", "[CLS]", "[SEP]"]
    tokens.append("[MASK]")
    fixed = {1012: ".", 1029: "?"}
    while len(tokens) < 1030:
        tokens.append(fixed.get(len(tokens), f"[unused{len(tokens)}]"))
    tokens.extend(dict.fromkeys(w for w in words if w not in tokens))
    while size is not None and len(tokens) < size:
        tokens.append(f"[unused{len(tokens)}]")
    return {t: i for i, t in enumerate(tokens)}


def tiny_vocab() -> dict[str, int]:
    """The tiny models' vocabulary: BERT's special ids, then ``WORDS``."""
    return bert_vocab(WORDS)


def write_tiny_models(
    root: Path,
    image_size: int = 64,
    seed: int = 0,
    detector_name: str = "grounding-dino-tiny",
    segmenter_name: str = "sam2.1-hiera-tiny",
) -> Path:
    """Write ``root/detector_name`` and ``root/segmenter_name``; returns ``root``.

    ``image_size`` (a multiple of 32) is the detector processor's shortest edge and SAM's input.
    """
    import torch

    if image_size % 32:
        raise ValueError("image_size must be a multiple of 32")
    root = Path(root)
    torch.manual_seed(seed)
    _write_detector(root / detector_name, image_size)
    _write_segmenter(root / segmenter_name, image_size)
    return root


def _write_detector(path: Path, image_size: int) -> None:
    from transformers import GroundingDinoConfig

    vocab = tiny_vocab()
    config = GroundingDinoConfig(
        backbone_config={
            "model_type": "swin",
            "embed_dim": 16,
            "depths": [1, 1, 1, 1],
            "num_heads": [1, 1, 1, 1],
            "window_size": 4,
            "image_size": image_size,
            "out_indices": [2, 3, 4],
        },
        text_config={
            "model_type": "bert",
            "vocab_size": len(vocab),
            "hidden_size": 32,
            "num_hidden_layers": 1,
            "num_attention_heads": 2,
            "intermediate_size": 64,
            "max_position_embeddings": 64,
        },
        d_model=32,
        encoder_layers=1,
        decoder_layers=2,
        encoder_ffn_dim=64,
        decoder_ffn_dim=64,
        encoder_attention_heads=2,
        decoder_attention_heads=2,
        num_queries=30,
        max_text_len=48,
    )
    save_detector(
        path, config, vocab, {"shortest_edge": image_size, "longest_edge": image_size * 3 // 2}
    )


def save_detector(path: Path, config, vocab: dict[str, int], size: dict[str, int]) -> None:
    """A GroundingDINO folder as the hub holds it: random weights of ``config``, the processor
    (PIL image processor resizing to ``size``, a BERT tokenizer over ``vocab``)."""
    from transformers import BertTokenizer, GroundingDinoForObjectDetection, GroundingDinoProcessor
    from transformers.models.grounding_dino.image_processing_pil_grounding_dino import (
        GroundingDinoImageProcessorPil,
    )

    GroundingDinoForObjectDetection(config).eval().save_pretrained(path)
    GroundingDinoProcessor(
        image_processor=GroundingDinoImageProcessorPil(size=size),
        tokenizer=BertTokenizer(vocab=vocab, do_lower_case=True),
    ).save_pretrained(path)


def _write_segmenter(path: Path, image_size: int) -> None:
    from transformers import Sam2Config

    s = image_size // 4  # Hiera's patch stride 4, then each stage halves
    hiera = {
        "model_type": "sam2_hiera_det_model",
        "hidden_size": 16,
        "image_size": [image_size, image_size],
        "blocks_per_stage": [1, 1, 2, 1],
        "embed_dim_per_stage": [16, 32, 64, 128],
        "num_attention_heads_per_stage": [1, 1, 1, 1],
        "window_size_per_stage": [4, 2, 2, 1],
        "global_attention_blocks": [3],
        "window_positional_embedding_background_size": [2, 2],
    }
    config = Sam2Config(
        vision_config={
            "backbone_config": hiera,
            "backbone_channel_list": [128, 64, 32, 16],
            "backbone_feature_sizes": [[s, s], [s // 2, s // 2], [s // 4, s // 4]],
            "fpn_hidden_size": 32,
        },
        prompt_encoder_config={"hidden_size": 32, "image_size": image_size, "patch_size": 16},
        mask_decoder_config={
            "hidden_size": 32,
            "mlp_dim": 64,
            "num_attention_heads": 2,
            "iou_head_hidden_dim": 32,
        },
    )
    save_segmenter(path, config, image_size)


def save_segmenter(path: Path, config, image_size: int) -> None:
    """A SAM 2.1 folder as the hub holds it: random weights of ``config`` and the preprocessor
    file (the backend reads its mean, std and rescale factor)."""
    from transformers import Sam2Model

    Sam2Model(config).eval().save_pretrained(path)
    preprocessor = {  # what the hub's folder holds
        "image_processor_type": "Sam2ImageProcessorFast",
        "image_mean": [0.485, 0.456, 0.406],
        "image_std": [0.229, 0.224, 0.225],
        "rescale_factor": 1 / 255,
        "size": {"height": image_size, "width": image_size},
    }
    (path / "preprocessor_config.json").write_text(json.dumps(preprocessor, indent=2))
