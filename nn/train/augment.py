"""Photometric augmentation of training frames (train.py --augment photometric).

The forest is the only training domain; the unseen worlds differ from it first in light and
colour (the plain field is a bright blue sky over green grass, the mountain white snow). A
network trained on the forest alone learns "dark frame = trunk ahead = stop" and stops in the
plain: the DAgger round-5 model predicts 0.06 m/s on the plain's recorded frames, but 0.54 m/s
on their grey versions and 1.07 m/s with red and blue swapped (0.78 m/s on forest frames).
Each training frame therefore gets, independently:

  - an overall gain (exposure) in [GAIN_MIN, GAIN_MAX], drawn log-uniform,
  - a gain per colour channel in [1 - CHANNEL_SPREAD, 1 + CHANNEL_SPREAD] (white balance),
  - a contrast factor around the frame's own mean in [CONTRAST_MIN, CONTRAST_MAX],
  - with probability PERMUTE_P, its colour channels in another order (one of the five other
    permutations): a green-blue field is then as familiar as a green-brown forest,
  - with probability GRAY_P, its grey version (the channel mean in all three channels),

then the result is rounded and limited to the pixel range 0..255, as a camera's would be.
Geometry is never changed (no flips or crops), so the labels stay exact. Only training batches
are augmented; validation and test sets are scored on the frames as recorded.

--augment hue keeps only the last two (channel order and grey): brightness and contrast, which
in the forest say "trunk close ahead", stay as recorded; only the hue is made uninformative.

The draws come from a numpy Generator seeded with (seed, epoch, batch position), so a run
resumed with --resume sees the same augmented batches it would have seen.
"""

import numpy as np

MODES = ("none", "photometric", "hue")

GAIN_MIN, GAIN_MAX = 0.6, 1.6        # exposure: darker and brighter than any forest frame
CHANNEL_SPREAD = 0.25                # white balance: each channel +-25 %
CONTRAST_MIN, CONTRAST_MAX = 0.6, 1.4
PERMUTE_P = 0.5
GRAY_P = 0.2
PIXEL_MAX = 255.0


_OTHER_ORDERS = ((0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0))   # all but (0, 1, 2)


def batch_rng(seed, epoch, pos):
    return np.random.default_rng([seed, epoch, pos, 0xA06])


def photometric(images, rng, gains=True):
    """images: uint8 (n, H, W, 3). Returns a new uint8 array of the same shape. gains=False
    (--augment hue): no exposure, white balance or contrast change; the same draws are made, so
    a frame's channel order and grey choice are those it gets in photometric mode."""
    if images.ndim != 4 or images.shape[-1] != 3 or images.dtype != np.uint8:
        raise ValueError("photometric(): expected uint8 (n, H, W, 3), got %s %s" % (images.dtype, images.shape))
    n = images.shape[0]
    x = images.astype(np.float32)
    gain = np.exp(rng.uniform(np.log(GAIN_MIN), np.log(GAIN_MAX), size=(n, 1, 1, 1)))
    chan = rng.uniform(1.0 - CHANNEL_SPREAD, 1.0 + CHANNEL_SPREAD, size=(n, 1, 1, 3))
    contrast = rng.uniform(CONTRAST_MIN, CONTRAST_MAX, size=(n, 1, 1, 1))
    permute = rng.random(size=n) < PERMUTE_P
    which = rng.integers(0, len(_OTHER_ORDERS), size=n)
    gray = rng.random(size=n) < GRAY_P
    if gains:
        x *= (gain * chan).astype(np.float32)
        mean = x.mean(axis=(1, 2, 3), keepdims=True)
        x = (x - mean) * contrast.astype(np.float32) + mean
    for k in np.flatnonzero(permute):
        x[k] = x[k][..., _OTHER_ORDERS[which[k]]]
    if gray.any():
        x[gray] = x[gray].mean(axis=3, keepdims=True)
    np.clip(np.rint(x), 0.0, PIXEL_MAX, out=x)
    return x.astype(np.uint8)


def apply(mode, images, rng):
    if mode == "none":
        return images
    if mode == "photometric":
        return photometric(images, rng)
    if mode == "hue":
        return photometric(images, rng, gains=False)
    raise ValueError("--augment %r: expected one of %s" % (mode, ", ".join(MODES)))
