"""OpenVLA-OFT's evaluation image pipeline without TensorFlow: 256 px camera frame -> 224 px model input.

What OFT runs (``experiments/robot/openvla_utils.py``, ``prepare_images_for_vla``), per upright frame:

1. ``resize_image_for_policy``: ``tf.image.encode_jpeg`` (default quality 95, 4:2:0 chroma) and decode,
   then ``tf.image.resize(..., "lanczos3", antialias=True)`` in float32, ``tf.round``, clip, uint8;
2. ``center_crop_image``: ``convert_image_dtype`` to float32 (x / 255), ``tf.image.crop_and_resize`` of the
   centred box of area 0.9 (side ``sqrt(0.9)``) back to 224 (bilinear), clip to [0, 1],
   ``convert_image_dtype`` back to uint8 (x * 255.5, truncated);
3. the HF processor's ``resize-naive`` resize to 224 is the identity on a 224 image.

Here step 1's JPEG round trip encodes with Pillow (quality 95, 4:2:0, as ``tf.image.encode_jpeg``'s defaults)
and decodes with libjpeg-turbo through ``simplejpeg`` with ``fastdct=True, fastupsample=False``: TF's
``decode_jpeg`` defaults to ``dct_method=""``, which is libjpeg's ``JDCT_IFAST`` ("INTEGER_FAST"), with fancy
upsampling. Pillow decodes with ``JDCT_ISLOW`` ("INTEGER_ACCURATE") and cannot be told otherwise: on real
libero_10 frames that moved 61-69% of the model-input pixels, mostly by one level (up to 9-10). The fast
decode after Pillow's encode reproduced TF's round trip bit for bit on 8 real frames in a measurement with
TF (issue 22); TF is not installable on this project's machines, so that was not re-run here: the tests pin
the decode to committed frames (``tests/libero_eval/frames``) and to its difference from Pillow's.

The resize re-implements TensorFlow's ``scale_and_translate`` kernel (``scale_and_translate_op.cc``: spans
centred at ``(x + 0.5) / scale``, Lanczos-3 of ``sampling_kernels.h`` widened by ``1 / scale`` when
downsampling, weights normalized per output, rows first then columns). Step 2 re-implements ``crop_and_resize_op.cc``'s bilinear sampling. How close this
is, is measured in ``tests/libero_eval/test_oft_image.py`` and stated in the README.
"""

from __future__ import annotations

import io
import math
from functools import lru_cache

import numpy as np

OFT_IMAGE_SIZE = 224
OFT_CROP_AREA = 0.9
JPEG_QUALITY = 95
_LANCZOS_RADIUS = 3.0
_PI = np.float32(3.14159265359)  # sampling_kernels.h's constant


def jpeg_round_trip(image: np.ndarray, quality: int = JPEG_QUALITY) -> np.ndarray:
    """Encode as JPEG (Pillow) and decode as TF does (libjpeg's fast integer IDCT, fancy upsampling), as
    OFT's resize does before resampling."""
    from PIL import Image

    try:
        import simplejpeg
    except ImportError:
        raise ImportError("libero_eval.oft_image: OFT's JPEG round trip decodes like TensorFlow (INTEGER_FAST), "
                          "which needs simplejpeg: pip install simplejpeg (in the 'libero' extra)") from None
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="JPEG", quality=quality, subsampling=2)
    return simplejpeg.decode_jpeg(buf.getvalue(), colorspace="RGB", fastdct=True, fastupsample=False)


def _lanczos3(x: np.ndarray) -> np.ndarray:
    x = np.abs(x).astype(np.float32)
    safe = np.where(x <= 1e-3, np.float32(1.0), x)
    r = np.float32(_LANCZOS_RADIUS)
    val = r * np.sin(_PI * safe) * np.sin(_PI * safe / r) / (_PI * _PI * safe * safe)
    return np.where(x > r, np.float32(0.0), np.where(x <= 1e-3, np.float32(1.0), val)).astype(np.float32)


@lru_cache(maxsize=16)
def lanczos3_matrix(out_size: int, in_size: int) -> np.ndarray:
    """``(out, in)`` float32 resampling weights of TF's antialiased Lanczos-3 ``scale_and_translate``."""
    scale = np.float32(out_size) / np.float32(in_size)
    inv_scale = np.float32(1.0) / scale
    kernel_scale = max(inv_scale, np.float32(1.0))
    support = np.float32(_LANCZOS_RADIUS) * kernel_scale
    m = np.zeros((out_size, in_size), dtype=np.float32)
    for x in range(out_size):
        sample = (np.float32(x) + np.float32(0.5)) * inv_scale
        start = min(max(int(math.ceil(sample - support - np.float32(0.5))), 0), in_size - 1)
        end = min(max(int(math.floor(sample + support - np.float32(0.5))), 0), in_size - 1) + 1
        src = np.arange(start, end, dtype=np.float32)
        w = _lanczos3((src + np.float32(0.5) - sample) * (np.float32(1.0) / kernel_scale))
        total = np.float32(w.sum(dtype=np.float32))
        if abs(total) >= 1000.0 * np.finfo(np.float32).tiny:
            w = w * (np.float32(1.0) / total)
        m[x, start:end] = w
    return m


def tf_lanczos3_resize(image: np.ndarray, size: int) -> np.ndarray:
    """uint8 ``(H, W, 3)`` -> float32 ``(size, size, 3)``: ``tf.image.resize(lanczos3, antialias=True)``."""
    x = image.astype(np.float32)
    rows = lanczos3_matrix(size, x.shape[0])
    cols = lanczos3_matrix(size, x.shape[1])
    inter = np.einsum("oh,hwc->owc", rows, x, dtype=np.float32)  # rows first, as GatherSpans
    return np.einsum("pw,owc->opc", cols, inter, dtype=np.float32)


def resize_for_policy(image: np.ndarray, size: int = OFT_IMAGE_SIZE, jpeg: bool = True) -> np.ndarray:
    """OFT's ``resize_image_for_policy``: JPEG round trip, Lanczos-3 resize, round (half to even), uint8."""
    if jpeg:
        image = jpeg_round_trip(image)
    return np.clip(np.round(tf_lanczos3_resize(image, size)), 0, 255).astype(np.uint8)


def tf_center_crop_resize(image: np.ndarray, crop_area: float = OFT_CROP_AREA,
                          size: int = OFT_IMAGE_SIZE) -> np.ndarray:
    """OFT's ``center_crop_image``: the centred ``crop_area`` box, bilinear ``crop_and_resize``, uint8."""
    f32 = np.float32
    img = image.astype(f32) * f32(1.0 / 255.0)
    side = f32(min(max(math.sqrt(crop_area), 0.0), 1.0))
    lo = (f32(1.0) - side) / f32(2.0)
    hi = lo + side
    out = []
    for axis_len in img.shape[:2]:
        step = (hi - lo) * f32(axis_len - 1) / f32(size - 1)
        out.append(lo * f32(axis_len - 1) + np.arange(size, dtype=f32) * step)
    in_y, in_x = out
    if in_y.min() < 0 or in_y.max() > img.shape[0] - 1 or in_x.min() < 0 or in_x.max() > img.shape[1] - 1:
        raise ValueError("tf_center_crop_resize: the crop box leaves the image (crop_area must be in (0, 1])")
    top, bottom = np.floor(in_y).astype(int), np.ceil(in_y).astype(int)
    left, right = np.floor(in_x).astype(int), np.ceil(in_x).astype(int)
    y_lerp = (in_y - top.astype(f32))[:, None, None]
    x_lerp = (in_x - left.astype(f32))[None, :, None]
    tl, tr = img[top][:, left], img[top][:, right]
    bl, br = img[bottom][:, left], img[bottom][:, right]
    upper = tl + (tr - tl) * x_lerp
    lower = bl + (br - bl) * x_lerp
    crop = np.clip(upper + (lower - upper) * y_lerp, 0.0, 1.0)
    return np.clip(crop * f32(255.5), 0, 255).astype(np.uint8)  # convert_image_dtype: scale, saturate, truncate


def oft_preprocess(image: np.ndarray, center_crop: bool = True, size: int = OFT_IMAGE_SIZE) -> np.ndarray:
    """An upright uint8 ``(H, W, 3)`` frame -> OFT's uint8 ``(size, size, 3)`` model input."""
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"oft_preprocess: expected a uint8 (H, W, 3) image, got {image.dtype} {image.shape}")
    if image.shape[:2] != (size, size):
        image = resize_for_policy(image, size)
    return tf_center_crop_resize(image, OFT_CROP_AREA, size) if center_crop else image
