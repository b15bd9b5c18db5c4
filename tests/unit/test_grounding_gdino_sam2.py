"""The gdino_sam2 backend on tiny random GroundingDINO and SAM 2.1 models built from configs.

Over 300 lines because the tiny models' setup is shared by every backend check.

The models are written to a temporary folder as downloaded weights would be and loaded through
the backend's own local-folder path. Where a test needs known outputs, a forward hook replaces
the model's logits (or mask logits) with hand-made ones; everything else runs the real code.
"""

import asyncio
import contextlib
import subprocess
import sys

import numpy as np
import PIL  # noqa: F401  (the grounding extra: a missing one fails here, never skips)
import pytest
import torch
import transformers  # noqa: F401

from navpatch.nodes import build_node
from navpatch.services.grounding.config import GroundingConfig
from navpatch.services.grounding.core import GroundingCore
from navpatch.services.grounding.gdino_sam2 import GdinoSam2Backend
from navpatch.services.grounding.hf_tiny import write_tiny_models
from navpatch.settings import load_settings
from navpatch.shared.bus import InprocBus
from navpatch.shared.codec import decode, encode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import (
    Detections,
    Proposal,
    ProposalSet,
    RgbImage,
)
from navpatch.shared.schemas import Intrinsics, Transform

H, W = 60, 80
PROPOSALS = [
    Proposal(
        category="traffic cone",
        phrase="Orange traffic cone",
        action="EXTEND",
        confidence=0.9,
        mode="AROUND",
        extent="medium",
    ),
    Proposal(category="curtain", phrase="hanging fabric curtain.", action="REMOVE", confidence=0.8),
    Proposal(
        category="floor cable", phrase="black cable on the floor", action="ADD", confidence=0.7
    ),
]
PROMPT = "orange traffic cone. hanging fabric curtain. black cable on the floor."


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    return write_tiny_models(tmp_path_factory.mktemp("models"), image_size=64)


@pytest.fixture(scope="module")
def backend(model_dir):
    return GdinoSam2Backend.from_options(model_dir=model_dir, warmup_image_hw=(48, 64))


def rgb(seq=0, stamp=0.5, size=(H, W)) -> RgbImage:
    h, w = size
    pixels = np.random.default_rng(seq).integers(0, 256, (h, w, 3), dtype=np.uint8)
    k = Intrinsics(fx=60.0, fy=60.0, cx=w / 2, cy=h / 2, width=w, height=h)
    return RgbImage(
        stamp=stamp, frame_id="cam", seq=seq, intrinsics=k, extrinsic=Transform(), image=pixels
    )


class Calls:
    """Counts a module's forward calls and keeps their keyword arguments."""

    def __init__(self, module):
        self.kwargs = []
        self._h = module.register_forward_pre_hook(self._pre, with_kwargs=True)

    def _pre(self, module, args, kwargs):
        self.kwargs.append(kwargs)

    def __len__(self):
        return len(self.kwargs)

    def remove(self):
        self._h.remove()


@pytest.fixture
def crafted(backend):
    """Set the detector's output: ``crafted({query: (phrase index, logit)}, boxes)``."""
    handles = []

    def install(rows: dict[int, tuple[int, float]], boxes: dict[int, tuple] | None = None):
        tok = backend.detector.processor.tokenizer
        enc = tok(PROMPT, return_offsets_mapping=True)
        starts = [0, *(i + 2 for i, c in enumerate(PROMPT) if c == ".")][:3]

        def phrase_of(a, b):  # index of the phrase a token lies in, by its start
            return sum(a >= s for s in starts) - 1 if b > a and PROMPT[a] != "." else None

        owner = [phrase_of(a, b) for a, b in enc["offset_mapping"]]

        def hook(module, args, out):
            logits = torch.full_like(out.logits, -10.0)
            for q, (k, value) in rows.items():
                for t, o in enumerate(owner):
                    if o == k:
                        logits[0, q, t] = value
            out.logits = logits
            for q, box in (boxes or {}).items():
                out.pred_boxes[0, q] = torch.tensor(box)
            return out

        handles.append(backend.detector.model.register_forward_hook(hook))

    yield install
    for h in handles:
        h.remove()


def test_missing_model_folder_is_a_clear_error(tmp_path, model_dir):
    with pytest.raises(FileNotFoundError, match="hf download IDEA-Research/grounding-dino-tiny"):
        GdinoSam2Backend.from_options(model_dir=tmp_path / "nowhere")
    with pytest.raises(FileNotFoundError, match="no model_dir"):
        GdinoSam2Backend.from_options()
    with pytest.raises(FileNotFoundError, match=r"facebook/sam2\.1-hiera-tiny"):
        GdinoSam2Backend.from_options(
            detector_path=str(model_dir / "grounding-dino-tiny"), segmenter_path=str(tmp_path)
        )


class SpyProcessor:
    """Records the text each processor call gets, and delegates everything."""

    def __init__(self, inner):
        self.inner, self.texts = inner, []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def __call__(self, **kw):
        self.texts.append(kw["text"])
        return self.inner(**kw)


def test_all_phrases_go_into_one_prompt_and_one_forward_pass(backend, monkeypatch):
    spy = SpyProcessor(backend.detector.processor)
    monkeypatch.setattr(backend.detector, "processor", spy)
    calls = Calls(backend.detector.model)
    try:
        backend.detect(rgb(), [*PROPOSALS, PROPOSALS[0].model_copy(update={"category": "cone"})])
    finally:
        calls.remove()
    assert spy.texts == [PROMPT]  # the duplicate phrase appears once
    assert len(calls) == 1


def test_boxes_map_back_to_proposals_by_token_span(backend, crafted):
    crafted(
        {0: (1, 4.0), 1: (0, 3.0), 2: (2, 2.0)},
        {0: (0.5, 0.5, 0.5, 0.5), 1: (0.25, 0.5, 0.25, 0.5), 2: (0.75, 0.75, 0.25, 0.25)},
    )
    found = backend.detect(rgb(), PROPOSALS)
    assert [d.category for d in found] == ["curtain", "traffic cone", "floor cable"]
    assert [d.action for d in found] == ["REMOVE", "EXTEND", "ADD"]
    assert (found[1].mode, found[1].extent) == ("AROUND", "medium")
    assert [d.score for d in found] == pytest.approx(torch.tensor([4.0, 3.0, 2.0]).sigmoid())
    expected = [(20, 15, 60, 45), (10, 15, 30, 45), (50, 37.5, 70, 52.5)]  # (cx, cy, w, h) * size
    for d, box in zip(found, expected, strict=True):
        assert d.box == pytest.approx(box, abs=1e-4)


def test_thresholds_are_respected(backend, crafted, monkeypatch):
    p = torch.logit(torch.tensor(0.3)).item()  # above text 0.25, below box 0.35
    crafted({0: (0, p), 1: (1, 2.0)}, {0: (0.5, 0.5, 0.5, 0.5), 1: (0.3, 0.3, 0.2, 0.2)})
    assert [d.category for d in backend.detect(rgb(), PROPOSALS)] == ["curtain"]
    lower = backend.options.model_copy(update={"box_threshold": 0.2})
    monkeypatch.setattr(backend, "options", lower)
    assert [d.category for d in backend.detect(rgb(), PROPOSALS)] == ["curtain", "traffic cone"]
    higher = lower.model_copy(update={"text_threshold": 0.35})
    monkeypatch.setattr(backend, "options", higher)
    assert [d.category for d in backend.detect(rgb(), PROPOSALS)] == ["curtain"]


def test_one_image_encoding_and_one_batched_decode_per_frame(backend, crafted):
    rows = {q: (q % 3, 3.0 - 0.1 * q) for q in range(5)}
    boxes = {q: (0.1 + 0.18 * q, 0.5, 0.15, 0.6) for q in range(5)}  # disjoint: no suppression
    crafted(rows, boxes)
    sam = backend.segmenter.model
    encoder, decoder, model = Calls(sam.vision_encoder), Calls(sam.mask_decoder), Calls(sam)
    try:
        found, boxes_px = backend.find_boxes(rgb().image, backend.phrases(PROPOSALS)[0])
        masks = backend.segment(rgb().image, boxes_px)
    finally:
        for c in (encoder, decoder, model):
            c.remove()
    assert len(found) == 5 and masks.shape == (5, H, W) and masks.dtype == bool
    assert (len(encoder), len(decoder), len(model)) == (1, 1, 1)
    assert model.kwargs[0]["input_boxes"].shape == (1, 5, 4)
    assert model.kwargs[0]["multimask_output"] is False


@contextlib.contextmanager
def box_masks(backend):
    """SAM's mask logits set to +10 inside each prompt box and -10 outside, while in use."""

    def hook(module, args, kwargs, out):
        boxes = kwargs["input_boxes"][0] / backend.segmenter.input_size
        h, w = out.pred_masks.shape[-2:]
        ys, xs = (torch.arange(h) + 0.5) / h, (torch.arange(w) + 0.5) / w
        for i, (x0, y0, x1, y1) in enumerate(boxes.float()):
            inside = ((ys >= y0) & (ys <= y1))[:, None] & ((xs >= x0) & (xs <= x1))[None, :]
            out.pred_masks[0, i, 0] = torch.where(inside, 10.0, -10.0)
        return out

    handle = backend.segmenter.model.register_forward_hook(hook, with_kwargs=True)
    try:
        yield
    finally:
        handle.remove()


def box_iou_px(mask: np.ndarray, box) -> float:
    """IoU of a mask with the pixels of a (x0, y0, x1, y1) box."""
    x0, y0, x1, y1 = box
    in_box = np.zeros(mask.shape, bool)
    in_box[round(y0) : round(y1), round(x0) : round(x1)] = True
    return (mask & in_box).sum() / (mask | in_box).sum()


def test_masks_are_full_size_follow_their_box_and_survive_the_codec(backend, crafted):
    crafted({0: (0, 3.0), 1: (1, 2.0)}, {0: (0.25, 0.5, 0.3, 0.6), 1: (0.7, 0.3, 0.4, 0.4)})
    image = rgb(seq=3)
    with box_masks(backend):
        found = backend.detect(image, PROPOSALS)
    msg = GroundingCore(GroundingConfig()).build(image, None, found)
    back = decode(encode(msg), Detections)
    assert len(back.detections) == 2 and back.image_width == W and back.image_height == H
    for d, d0 in zip(back.detections, found, strict=True):
        mask = d.mask.to_array()
        assert mask.shape == (H, W)
        np.testing.assert_array_equal(mask, d0.mask.to_array())
        assert box_iou_px(mask, d.box) > 0.8


def test_several_detections_of_one_phrase_are_separate_instances(backend, crafted):
    cones = {0: (0.15, 0.5, 0.25, 0.5), 1: (0.5, 0.5, 0.25, 0.5), 2: (0.85, 0.5, 0.25, 0.5)}
    crafted(
        {0: (0, 3.0), 1: (0, 2.5), 2: (0, 2.0), 3: (0, 1.5), 4: (1, 1.0)},
        {**cones, 3: (0.16, 0.5, 0.25, 0.5), 4: (0.15, 0.5, 0.25, 0.5)},
    )  # query 3: a duplicate of cone 0 (suppressed); query 4: the same box, another phrase
    image = rgb(seq=5)
    with box_masks(backend):
        found = backend.detect(image, PROPOSALS)
    assert [d.category for d in found] == ["traffic cone"] * 3 + ["curtain"]
    cones_found = found[:3]
    assert all((d.action, d.mode, d.extent) == ("EXTEND", "AROUND", "medium") for d in cones_found)
    xs = [0.5 * (d.box[0] + d.box[2]) / W for d in cones_found]
    assert xs == pytest.approx([0.15, 0.5, 0.85], abs=1e-4)
    masks = [d.mask.to_array() for d in cones_found]
    for i, mask in enumerate(masks):
        assert box_iou_px(mask, cones_found[i].box) > 0.7  # SAM's low-res logits, upsampled
        for other in masks[i + 1 :]:
            assert not (mask & other).any()  # three instances, not one merged object
    msg = decode(encode(GroundingCore(GroundingConfig()).build(image, None, found)), Detections)
    assert [d.category for d in msg.detections].count("traffic cone") == 3


def test_an_image_of_another_size_gets_masks_of_its_own_size(backend, crafted):
    crafted({0: (0, 3.0), 1: (2, 2.0)}, {0: (0.5, 0.5, 0.4, 0.4), 1: (0.25, 0.7, 0.4, 0.4)})
    for h, w in ((90, 160), (100, 40)):  # wider and taller than the warm-up's 64 x 48
        with box_masks(backend):
            found = backend.detect(rgb(size=(h, w)), PROPOSALS)
        assert [d.category for d in found] == ["traffic cone", "floor cable"]
        assert found[0].box == pytest.approx((0.3 * w, 0.3 * h, 0.7 * w, 0.7 * h), abs=1e-3)
        for d in found:
            mask = d.mask.to_array()
            assert mask.shape == (h, w) and box_iou_px(mask, d.box) > 0.75  # low-res logits


def test_an_image_too_small_or_too_elongated_is_refused_before_any_model_runs(backend):
    calls = [Calls(backend.detector.model), Calls(backend.segmenter.model)]
    try:
        for h, w in ((1, 1), (31, 200), (40, 161), (480, 8)):
            with pytest.raises(ValueError, match=rf"image {w}x{h}: (shorter side|aspect)"):
                backend.detect(rgb(size=(h, w)), PROPOSALS)
    finally:
        for c in calls:
            c.remove()
    assert [len(c) for c in calls] == [0, 0]


def test_an_empty_prompt_means_no_forward_pass(backend):
    counts = [Calls(backend.detector.model), Calls(backend.segmenter.model)]
    dots = Proposal(category="x", phrase="..", action="ADD", confidence=0.9)
    try:
        assert backend.detect(rgb(), []) == []
        assert backend.detect(rgb(), [dots]) == []  # nothing left of the phrase
        found, boxes = backend.find_boxes(rgb().image, [])
        assert len(found) == 0 and boxes.shape == (0, 4)
    finally:
        for c in counts:
            c.remove()
    assert [len(c) for c in counts] == [0, 0]
    # an empty phrase among others is left out of the prompt
    assert backend.phrases([dots, *PROPOSALS])[0] == backend.phrases(PROPOSALS)[0]


def test_nothing_found_is_an_empty_answer_without_segmentation(backend, crafted):
    crafted({})
    sam = Calls(backend.segmenter.model)
    try:
        found = backend.detect(rgb(), PROPOSALS)
    finally:
        sam.remove()
    assert found == [] and len(sam) == 0
    msg = decode(encode(GroundingCore(GroundingConfig()).build(rgb(), None, found)), Detections)
    assert msg.detections == []


def test_defaults_keep_detector_fp32_and_cpu_fp32(backend):
    assert backend.dtypes == {"detector": "float32", "segmenter": "float32"}
    assert str(backend.device) == "cpu"
    from navpatch.services.grounding import hf_models

    cuda = torch.device("cuda")
    assert hf_models.resolve_dtype("auto", cuda) == torch.bfloat16
    assert hf_models.resolve_dtype("auto", torch.device("cpu")) == torch.float32


def test_backend_in_the_grounding_node_on_the_inprocess_bus(model_dir):
    options = {"model_dir": str(model_dir), "warmup_image_hw": [48, 64]}
    settings = load_settings(grounding={"backend": "gdino_sam2", "backend_options": options})
    keys = Keys(settings.robot_id)

    async def go():
        bus = InprocBus()
        out = []
        bus.subscribe(keys.detections, lambda k, p: out.append(decode(p, Detections)))
        node = build_node("grounding", bus, settings)
        await node.start()
        ps = ProposalSet(stamp=0.0, frame_id="cam", seq=7, valid_from=0.0, proposals=PROPOSALS)
        for msg, key in ((ps, keys.proposals), (rgb(seq=1, stamp=0.4), keys.rgb)):
            bus.publisher(key).put(encode(msg))
            await bus.drain()
        for seq in (2, 3, 4):  # a burst while busy: latest-only keeps the newest frame
            bus.publisher(keys.rgb).put(encode(rgb(seq=seq, stamp=0.4 + 0.1 * seq)))
        await bus.drain()
        await node.on_stop()
        await bus.close()
        return node, out

    node, out = asyncio.run(go())
    assert isinstance(node.backend, GdinoSam2Backend)
    assert node.counters["errors"] == 0
    assert [d.image_seq for d in out] == [1, 4] and out[0].proposal_seq == 7
    assert out[0].detections  # random weights fire on something
    cats = {p.category for p in PROPOSALS}
    assert all(d.category in cats and d.mask.width == W for d in out[0].detections)


def test_other_services_never_import_torch():
    code = (
        "import sys\n"
        "from navpatch.nodes import build_node\n"
        "from navpatch.services.grounding import gdino_sam2\n"
        "from navpatch.settings import load_settings\n"
        "from navpatch.shared.backends import ensure_backend_registered\n"
        "assert ensure_backend_registered('grounding', 'gdino_sam2').resolve()\n"
        "load_settings(grounding={'backend': 'gdino_sam2'})\n"
        "print('torch' in sys.modules, 'transformers' in sys.modules)\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert run.stdout.split() == ["False", "False"]
