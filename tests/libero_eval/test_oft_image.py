"""OFT's image pipeline without TensorFlow, against float64 references written here from the TF kernels.

References follow ``scale_and_translate_op.cc`` (spans, antialiased Lanczos-3 of ``sampling_kernels.h``),
``crop_and_resize_op.cc`` (bilinear, ``in_y = y1 (H - 1) + y (y2 - y1) (H - 1) / (crop_h - 1)``) and
``image_ops_impl.convert_image_dtype`` (float -> uint8: ``x * 255.5`` saturated and truncated).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from libero_eval.oft_image import (jpeg_round_trip, oft_preprocess, resize_for_policy, tf_center_crop_resize,
                                   tf_lanczos3_resize)


def _frame(h: int = 256, w: int = 256, seed: int = 0) -> np.ndarray:
    """A camera-like frame: smooth gradients, edges and some noise."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w] / max(h, w)
    base = np.stack([np.sin(6 * xx + 2 * yy), np.cos(5 * yy - xx), xx * yy], axis=-1) * 90 + 120
    base[h // 3: h // 2, w // 4: w // 2] = [230, 40, 30]
    return np.clip(base + rng.normal(0, 6, base.shape), 0, 255).astype(np.uint8)


def _lanczos3_ref(x: float) -> float:
    x = abs(x)
    if x > 3.0:
        return 0.0
    if x <= 1e-3:
        return 1.0
    return 3.0 * math.sin(math.pi * x) * math.sin(math.pi * x / 3.0) / (math.pi * math.pi * x * x)


def _weights_ref(out_size: int, in_size: int) -> np.ndarray:
    scale = out_size / in_size
    ks = max(1.0 / scale, 1.0)
    m = np.zeros((out_size, in_size))
    for o in range(out_size):
        centre = (o + 0.5) / scale
        lo = min(max(math.ceil(centre - 3.0 * ks - 0.5), 0), in_size - 1)
        hi = min(max(math.floor(centre + 3.0 * ks - 0.5), 0), in_size - 1) + 1
        w = np.array([_lanczos3_ref((s + 0.5 - centre) / ks) for s in range(lo, hi)])
        m[o, lo:hi] = w / w.sum()
    return m


def test_lanczos_resize_matches_a_float64_reference_to_one_level():
    img = _frame()
    ref = np.clip(np.round(np.einsum("pw,owc->opc", _weights_ref(224, 256),
                                     np.einsum("oh,hwc->owc", _weights_ref(224, 256), img.astype(np.float64)))),
                  0, 255)
    ours = np.clip(np.round(tf_lanczos3_resize(img, 224)), 0, 255)
    diff = np.abs(ours - ref)
    assert diff.max() <= 1 and (diff > 0).mean() < 1e-3
    # a naive port (Pillow's LANCZOS: fixed-point, 8-bit intermediate) is measurably further off
    from PIL import Image

    pil = np.asarray(Image.fromarray(img).resize((224, 224), Image.Resampling.LANCZOS)).astype(np.float64)
    assert np.abs(pil - ref).mean() > np.abs(ours - ref).mean()


def _crop_ref(img: np.ndarray, area: float, size: int) -> np.ndarray:
    side = math.sqrt(area)
    y1 = (1.0 - side) / 2.0
    x = img.astype(np.float64) / 255.0
    h, w = img.shape[:2]
    out = np.zeros((size, size, 3))
    for i in range(size):
        sy = y1 * (h - 1) + i * side * (h - 1) / (size - 1)
        t, b = math.floor(sy), math.ceil(sy)
        for j in range(size):
            sx = y1 * (w - 1) + j * side * (w - 1) / (size - 1)
            lft, rgt = math.floor(sx), math.ceil(sx)
            top = x[t, lft] + (x[t, rgt] - x[t, lft]) * (sx - lft)
            bot = x[b, lft] + (x[b, rgt] - x[b, lft]) * (sx - lft)
            out[i, j] = top + (bot - top) * (sy - t)
    return np.floor(np.clip(out, 0, 1) * 255.5)


def test_center_crop_matches_a_float64_reference():
    img = _frame(64, 64, seed=1)
    diff = np.abs(tf_center_crop_resize(img, 0.9, 64).astype(np.float64) - _crop_ref(img, 0.9, 64))
    assert diff.max() <= 1 and (diff > 0).mean() < 0.01
    assert tf_center_crop_resize(img, 1.0, 64).shape == (64, 64, 3)


def test_full_pipeline_shapes_and_jpeg_is_lossy_but_close():
    pytest.importorskip("simplejpeg")
    img = _frame()
    j = jpeg_round_trip(img)
    assert j.shape == img.shape and 0 < np.abs(j.astype(int) - img).mean() < 8  # noisy frame
    out = oft_preprocess(img)
    assert out.shape == (224, 224, 3) and out.dtype == np.uint8
    no_jpeg = resize_for_policy(img, jpeg=False)
    assert 0 < np.abs(no_jpeg.astype(int) - resize_for_policy(img)).mean() < 8
    assert np.array_equal(oft_preprocess(out, center_crop=False), out)  # 224 input: no resize, as OFT


def test_bad_images_are_clear_errors():
    with pytest.raises(ValueError, match="uint8"):
        oft_preprocess(np.zeros((256, 256, 3), np.float32))
    with pytest.raises(ValueError, match="H, W, 3"):
        oft_preprocess(np.zeros((256, 256), np.uint8))


FRAMES = Path(__file__).parent / "frames"


def _png(name: str) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(FRAMES / name).convert("RGB"))


@pytest.mark.parametrize("camera", ["agentview", "wrist"])
def test_the_jpeg_round_trip_decodes_like_tensorflow_not_like_pillow(camera):
    """On real libero_10 frames (upright, after the 10 wait steps of task 0, trial 0): the round trip equals the
    committed fast-IDCT decode (written with simplejpeg 1.9.0, fastdct=True, fastupsample=False, after Pillow's
    q95 4:2:0 encode; the combination that matched TF bit for bit in issue 22's measurement; TF itself cannot be
    installed here), and it is not Pillow's accurate decode, which moves most model-input pixels a level."""
    pytest.importorskip("simplejpeg")
    import io

    from PIL import Image

    frame = _png(f"libero_10_task0_{camera}.png")
    got = jpeg_round_trip(frame)
    np.testing.assert_array_equal(got, _png(f"libero_10_task0_{camera}.fast_round_trip.png"))
    buf = io.BytesIO()
    Image.fromarray(frame).save(buf, format="JPEG", quality=95, subsampling=2)
    accurate = np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGB"))
    model_input = tf_center_crop_resize(resize_for_policy(frame))
    accurate_input = tf_center_crop_resize(np.clip(np.round(tf_lanczos3_resize(accurate, 224)), 0, 255).astype(np.uint8))
    diff = np.abs(model_input.astype(int) - accurate_input)
    assert 0.5 < (diff > 0).mean() < 0.8 and 1 <= diff.max() <= 16  # measured: 61-69%, max 9-10
