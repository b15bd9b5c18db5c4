"""The gdino_sam2 backend's GPU speed levers, on the cpu: each works or is a described no-op.

The torch preprocessing is checked against transformers' PIL processor (the tiny model's and the
hub's 800 / 1333 sizes); the other levers must leave the results as they were (TF32 and the
concurrent encoder) or change only what they say (the detector's input size). torch.compile is
checked for its plumbing only: a real compile of even the tiny detector takes about a minute here.
"""

import threading

import numpy as np
import PIL  # noqa: F401  (the grounding extra: a missing one fails here, never skips)
import pytest
import torch
from PIL import Image
from transformers.models.grounding_dino.image_processing_pil_grounding_dino import (
    GroundingDinoImageProcessorPil,
)

from navpatch.services.grounding import hf_speed
from navpatch.services.grounding.gdino_sam2 import GdinoSam2Backend
from navpatch.services.grounding.hf_tiny import write_tiny_models

PHRASES = ["orange traffic cone", "hanging fabric curtain"]
ONE_LEVEL = 1 / 255 / 0.224  # one uint8 step after normalisation (the smallest std, 0.224)


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    return write_tiny_models(tmp_path_factory.mktemp("models"), image_size=64)


def make(model_dir, **options):
    opts = {"box_threshold": 0.0, "text_threshold": 0.0, "max_boxes": 5, "warmup": False}
    return GdinoSam2Backend.from_options(model_dir=model_dir, device="cpu", **(opts | options))


def image(h=60, w=80, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


@pytest.mark.parametrize(
    ("size", "hw"),
    [
        ({"shortest_edge": 800, "longest_edge": 1333}, (480, 640)),  # the hub's: upscaled
        ({"shortest_edge": 800, "longest_edge": 1333}, (300, 1200)),  # the longest edge binds
        ({"shortest_edge": 64, "longest_edge": 96}, (480, 640)),  # shrunk: antialiased
        ({"shortest_edge": 64, "longest_edge": 96}, (100, 40)),
        ({"shortest_edge": 64, "longest_edge": 96}, (64, 80)),  # no resize
    ],
)
def test_torch_preprocessing_gives_the_processors_pixel_values(size, hw):
    processor = GroundingDinoImageProcessorPil(size=size)
    img = image(*hw)
    ref = processor(Image.fromarray(img), return_tensors="pt")
    got = hf_speed.TorchPixels(processor, size, torch.device("cpu"))(img, torch.float32)
    assert got["pixel_values"].shape == ref["pixel_values"].shape
    assert got["pixel_values"].is_contiguous()  # a channels-last input slows the detector 60x
    diff = (got["pixel_values"] - ref["pixel_values"]).abs()
    # PIL resizes the 8-bit image with its own fixed-point rounding: at most one level apart
    assert diff.max().item() <= ONE_LEVEL + 1e-5
    assert diff.mean().item() < 0.3 * ONE_LEVEL
    torch.testing.assert_close(got["pixel_mask"], ref["pixel_mask"].long())


def test_torch_preprocessing_in_the_backend(model_dir):
    fed = []
    backend = make(model_dir, detector_preprocess="torch")
    hook = backend.detector.model.register_forward_pre_hook(
        lambda m, a, kw: fed.append(kw["pixel_values"].shape), with_kwargs=True
    )
    try:
        found, _ = backend.find_boxes(image(), PHRASES)
    finally:
        hook.remove()
    assert fed == [torch.Size([1, 3, 64, 85])] and len(found) == 5
    assert backend.describe()["speed"]["detector_preprocess"] == "torch"


def test_shortest_edge_sets_the_detector_input_size(model_dir):
    assert hf_speed.detector_size(GroundingDinoImageProcessorPil().size, 600) == {
        "shortest_edge": 600,
        "longest_edge": 1000,
    }
    own = GroundingDinoImageProcessorPil().size
    assert hf_speed.detector_size(own, 480) == {"shortest_edge": 480, "longest_edge": 800}
    assert hf_speed.detector_size(own, None) == {"shortest_edge": 800, "longest_edge": 1333}
    for preprocess in ("processor", "torch"):
        fed = []
        backend = make(model_dir, detector_shortest_edge=96, detector_preprocess=preprocess)
        backend.detector.model.register_forward_pre_hook(
            lambda m, a, kw, fed=fed: fed.append(kw["pixel_values"].shape[-2:]), with_kwargs=True
        )
        backend.find_boxes(image(), PHRASES)
        assert fed == [(96, 128)]
        assert backend.describe()["speed"]["detector_size"] == {
            "shortest_edge": 96,
            "longest_edge": 144,
        }


def test_tf32_is_a_described_no_op_on_cpu(model_dir):
    base, fast = make(model_dir), make(model_dir, detector_tf32=True)
    before = torch.backends.cuda.matmul.fp32_precision
    (f0, b0), (f1, b1) = (b.find_boxes(image(), PHRASES) for b in (base, fast))
    np.testing.assert_array_equal(b0, b1)
    np.testing.assert_array_equal(f0.score, f1.score)
    assert torch.backends.cuda.matmul.fp32_precision == before
    assert fast.describe()["speed"]["detector_tf32"] == "no-op on cpu"
    assert base.describe()["speed"]["detector_tf32"] == "off"


def test_concurrent_encoder_gives_the_same_masks_from_its_worker(model_dir, monkeypatch):
    base, side = make(model_dir), make(model_dir, segmenter_concurrent=True)
    threads = []
    embed = side.segmenter.embed

    def spy(pixels):
        threads.append(threading.current_thread().name)
        return embed(pixels)

    monkeypatch.setattr(side.segmenter, "embed", spy)
    boxes = {}

    def keep(name, backend):
        real = backend.segment

        def segment(pixels, boxes_px, embedding=None):
            boxes[name] = boxes_px
            return real(pixels, boxes_px, embedding)

        monkeypatch.setattr(backend, "segment", segment)

    from navpatch.shared.messages import Proposal, RgbImage
    from navpatch.shared.schemas import Intrinsics, Transform

    k = Intrinsics(fx=60.0, fy=60.0, cx=40, cy=30, width=80, height=60)
    rgb = RgbImage(
        stamp=0.0, frame_id="c", seq=0, intrinsics=k, extrinsic=Transform(), image=image()
    )
    props = [Proposal(category="cone", phrase=p, action="ADD", confidence=0.9) for p in PHRASES]
    keep("base", base)
    keep("side", side)
    d0, d1 = base.detect(rgb, props), side.detect(rgb, props)
    assert len(threads) == 1 and threads[0].startswith("sam-embed")
    np.testing.assert_array_equal(boxes["base"], boxes["side"])
    assert [d.mask.to_array().tolist() for d in d0] == [d.mask.to_array().tolist() for d in d1]
    assert side.describe()["speed"]["segmenter_concurrent"] == "cpu thread"
    side.close()


def test_compile_compiles_the_detector_and_the_image_encoder(model_dir, monkeypatch):
    calls = []
    monkeypatch.setattr(
        torch.nn.Module, "compile", lambda self, **kw: calls.append((type(self).__name__, kw))
    )
    backend = make(model_dir, compile=True, compile_backend="eager")
    assert calls == [
        ("GroundingDinoForObjectDetection", {"backend": "eager"}),
        ("Sam2VisionModel", {"backend": "eager"}),
    ]
    assert backend.describe()["speed"]["compiled"] == [
        "detector (eager)",
        "segmenter.vision_encoder (eager)",
    ]
    assert make(model_dir).describe()["speed"]["compiled"] == []
