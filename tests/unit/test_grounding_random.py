"""The real GroundingDINO-tiny and SAM 2.1 hiera-tiny architectures of ``hf_random``.

No forward pass: at 640 x 480 one frame takes tens of seconds on this CPU (GroundingDINO sees
1067 x 800). The models are built on the meta device, which allocates nothing, so parameter
counts come in about a second; one test writes the folder (0.8 GB) and loads it through the
backend without warm-up (about 6 s here). The GPU check (``deploy/gpu_check.sh``) runs them.
"""

import json

import torch  # the grounding extra: a missing one fails here, never skips
from transformers import (
    BertTokenizer,
    GroundingDinoConfig,
    Sam2Config,
    Sam2VideoConfig,
    Sam2VideoModel,
)

from navpatch.bench_grounding import bench_proposals
from navpatch.services.grounding import hf_random
from navpatch.services.grounding.phrases import build_prompt, normalize_phrase


def test_parameter_counts_are_those_of_the_published_models():
    counts = hf_random.parameter_counts()
    assert 171e6 < counts["detector"] < 174e6  # grounding-dino-tiny: 172.2 M
    # Sam2Model is SAM 2's image model; the hub's 38.9 M also count the video memory modules
    assert 31e6 < counts["segmenter"] < 32e6
    c = hf_random.segmenter_config()
    video = Sam2VideoConfig(
        vision_config=c.vision_config.to_dict(),
        prompt_encoder_config=c.prompt_encoder_config.to_dict(),
        mask_decoder_config=c.mask_decoder_config.to_dict(),
    )
    with torch.device("meta"):
        n_video = sum(p.numel() for p in Sam2VideoModel(video).parameters())
    assert 38.5e6 < n_video < 39.5e6


def test_configs_are_transformers_defaults_for_the_same_checkpoints():
    assert hf_random.detector_config().to_dict() == GroundingDinoConfig().to_dict()
    assert hf_random.segmenter_config().to_dict() == Sam2Config().to_dict()
    backbone = hf_random.detector_config().backbone_config
    assert (backbone.embed_dim, list(backbone.depths), backbone.window_size) == (
        96,
        [2, 2, 6, 2],
        7,
    )


def test_local_tokenizer_has_bert_size_ids_and_one_token_per_word():
    vocab = hf_random.full_vocab()
    assert len(vocab) == 30522 == len(set(vocab.values()))
    ids = {t: vocab[t] for t in ("[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", ".", "?")}
    assert ids == {"[PAD]": 0, "[UNK]": 100, "[CLS]": 101, "[SEP]": 102, "[MASK]": 103} | {
        ".": 1012,
        "?": 1029,
    }
    tok = BertTokenizer(vocab=vocab, do_lower_case=True)
    phrases = [normalize_phrase(p.phrase) for p in bench_proposals(8)]
    prompt = build_prompt(phrases)[0]
    tokens = tok(prompt)["input_ids"]
    assert vocab["[UNK]"] not in tokens
    assert len(tokens) == 2 + sum(len(p.split()) + 1 for p in phrases)  # words, dots, CLS/SEP
    assert vocab["[UNK]"] not in tok("an unlisted word")["input_ids"]  # spelled in letters


def test_write_random_models_lays_out_both_folders_with_a_marker(tmp_path, monkeypatch):
    saved = {}
    monkeypatch.setattr(hf_random, "save_detector", lambda p, c, v, s: saved.update(det=(p, v, s)))
    monkeypatch.setattr(hf_random, "save_segmenter", lambda p, c, s: saved.update(seg=(p, s)))
    for sub in ("grounding-dino-tiny", "sam2.1-hiera-tiny"):
        (tmp_path / sub).mkdir()
    assert hf_random.write_random_models(tmp_path) == tmp_path
    path, vocab, size = saved["det"]
    assert path == tmp_path / "grounding-dino-tiny" and len(vocab) == 30522
    assert size == {"shortest_edge": 800, "longest_edge": 1333}
    assert saved["seg"] == (tmp_path / "sam2.1-hiera-tiny", 1024)
    note = json.loads((tmp_path / "sam2.1-hiera-tiny" / hf_random.MARKER).read_text())
    assert note == {"weights": "random", "seed": 0, "architecture_of": "facebook/sam2.1-hiera-tiny"}
    assert hf_random.is_random(tmp_path / "grounding-dino-tiny") and not hf_random.is_random(
        tmp_path
    )


def test_the_written_folder_loads_through_the_backend_path(tmp_path):
    from navpatch.services.grounding.gdino_sam2 import GdinoSam2Backend

    hf_random.write_random_models(tmp_path)  # float32 on disk, as the hub's: about 0.8 GB
    backend = GdinoSam2Backend.from_options(model_dir=tmp_path, device="cpu", warmup=False)
    try:
        assert backend.segmenter.input_size == 1024
        processor = backend.detector.processor
        assert processor.image_processor.size.shortest_edge == 800
        vocab = hf_random.full_vocab()
        words = [vocab[w] for w in ("orange", "traffic", "cone")]
        assert processor.tokenizer("orange traffic cone.")["input_ids"] == [101, *words, 1012, 102]
    finally:
        backend.close()
