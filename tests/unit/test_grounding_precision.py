"""SAM 2.1 in bfloat16 against float32: box prompts reach the prompt encoder unrounded, and the
masks of the two precisions agree but for pixels on the mask boundary.

The tiny random segmenter of ``hf_tiny`` is made well-conditioned for the mask comparison: with
transformers' initialisation its mask logits are about 1e-5, so any rounding flips a third of the
pixels and the comparison says nothing. Scaling the mask decoder's output hypernetworks by 3e5
brings the logits to a few units (median |logit| about 4, as a trained model's away from edges),
and the dynamic multimask choice is switched off: at random weights the single mask's stability
score sits at its 0.98 threshold, so which of four masks comes out is a coin toss in either
precision. What is left is the precision of the same computation.
"""

import shutil

import numpy as np
import PIL  # noqa: F401  (the grounding extra: a missing one fails here, never skips)
import pytest
import torch
from transformers import Sam2Model

from navpatch.services.grounding import hf_models
from navpatch.services.grounding.hf_tiny import write_tiny_models

H, W = 120, 160
SIZE = 64
BOXES = np.array(
    [
        [10.3, 20.7, 70.1, 100.9],
        [50.5, 5.2, 150.8, 60.4],
        [0, 0, 160, 120],
        [80.2, 40.6, 120.3, 110],
    ]
)
CPU = torch.device("cpu")


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """The tiny segmenter, its logits scaled to a trained model's range (see the docstring)."""
    root = write_tiny_models(tmp_path_factory.mktemp("models"), image_size=SIZE)
    src, dst = root / "sam2.1-hiera-tiny", root / "sam-conditioned"
    model = Sam2Model.from_pretrained(src)
    with torch.no_grad():
        for mlp in model.mask_decoder.output_hypernetworks_mlps:
            mlp.proj_out.weight.mul_(3e5)
            mlp.proj_out.bias.mul_(3e5)
    model.config.mask_decoder_config.dynamic_multimask_via_stability = False
    model.save_pretrained(dst)
    shutil.copy(src / "preprocessor_config.json", dst)
    return dst


@pytest.fixture(scope="module")
def pair(folder):
    return (
        hf_models.Segmenter(folder, CPU, torch.float32),
        hf_models.Segmenter(folder, CPU, torch.bfloat16),
    )


def mask_logits(seg: hf_models.Segmenter, image: np.ndarray) -> np.ndarray:
    """(N, H, W) full-size float32 mask logits of ``BOXES``, captured from ``decode``."""
    got = []
    handle = seg.model.register_forward_hook(lambda m, a, out: got.append(out.pred_masks.float()))
    try:
        masks = seg.decode(seg.embed(image), BOXES, H, W)
    finally:
        handle.remove()
    low = got[0][0, :, :1]
    full = torch.nn.functional.interpolate(low, size=(H, W), mode="bilinear", align_corners=False)
    logits = full[:, 0].numpy()
    np.testing.assert_array_equal(masks, logits > seg.mask_threshold)
    return logits


def test_boxes_reach_the_prompt_encoder_in_float32_unrounded(pair):
    f32, b16 = pair
    seen = {}
    pe = b16.model.prompt_encoder
    hooks = [
        pe.register_forward_pre_hook(
            lambda m, a, kw: seen.update(boxes=kw["input_boxes"].clone()), with_kwargs=True
        ),
        pe.shared_embedding.register_forward_pre_hook(
            lambda m, a: None if "coords" in seen else seen.update(coords=a[0].clone())
        ),
        pe.register_forward_hook(lambda m, a, out: seen.update(sparse=out[0].clone())),
    ]
    image = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    try:
        b16.decode(b16.embed(image), BOXES, H, W)
    finally:
        for h in hooks:
            h.remove()
    exact = torch.tensor(BOXES * (SIZE / np.array([W, H, W, H])), dtype=torch.float32)
    assert seen["boxes"].dtype == torch.float32
    torch.testing.assert_close(seen["boxes"][0], exact, rtol=0, atol=0)
    corners = seen["coords"][0, :, :2].reshape(-1, 4)  # the +0.5 pixel-centre shift, in float32
    assert seen["coords"].dtype == torch.float32
    torch.testing.assert_close(corners, exact + 0.5, rtol=0, atol=0)
    assert (exact.to(torch.bfloat16).float() != exact).any()  # bfloat16 would have rounded them
    for name in ("prompt_encoder.shared_embedding", "shared_image_embedding"):
        kept = b16.model.get_submodule(name).positional_embedding
        assert kept.dtype == torch.float32  # the checkpoint's own float32 projection
        torch.testing.assert_close(kept, f32.model.get_submodule(name).positional_embedding)
    # the box embedding is float32's, rounded once to bfloat16 for the decoder
    assert seen["sparse"].dtype == torch.bfloat16
    with torch.inference_mode():
        ref = f32.model.prompt_encoder(None, None, exact[None], None)[0]
    err = (seen["sparse"].float() - ref).abs().max().item()
    assert err <= 2**-7 * ref.abs().max().item()


def test_bfloat16_masks_match_float32_but_on_the_boundary(pair):
    f32, b16 = pair
    rng = np.random.default_rng(1)
    flipped, total = 0, 0
    for _ in range(3):
        image = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
        ref, got = mask_logits(f32, image), mask_logits(b16, image)
        assert np.median(np.abs(ref)) > 1.0  # well-conditioned: a flip is a boundary pixel
        differ = (ref > 0) != (got > 0)
        # bfloat16 keeps 8 significant bits: logit errors are a few % of the logits' scale, so a
        # pixel may change only where float32's logit is that close to the threshold (measured:
        # the largest such |logit| is 1.6 % of the frame's largest)
        assert np.abs(ref[differ]).max(initial=0.0) < 0.05 * np.abs(ref).max()
        flipped, total = flipped + differ.sum(), total + differ.size
    assert flipped / total < 0.01  # measured 0.2-0.3 % (boundary pixels of four masks)
