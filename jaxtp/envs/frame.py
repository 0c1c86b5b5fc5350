"""One RGB frame of the plane task (Pillow): the arena, the target and the point mass.

Used by the Gymnasium environment's ``render_mode="rgb_array"``; pure numpy in, ``uint8`` out.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

BACKGROUND = (255, 255, 255)
ARENA = (200, 200, 200)
TARGET = (214, 39, 40)
AGENT = (31, 119, 180)
TRAIL = (150, 190, 220)


def draw_frame(pos, target, x_max: float = 1.0, size: int = 256, trail=None) -> np.ndarray:
    """``[size, size, 3]`` uint8: ``pos [2]`` as a blue disc, ``target [>=2]`` as a red ring
    (its velocity, when given as ``target[2:4]``, as a red line), ``trail [N, 2]`` of past
    positions as a light line; the square ``±x_max`` is the arena."""
    img = Image.new("RGB", (size, size), BACKGROUND)
    draw = ImageDraw.Draw(img)
    margin = size * 0.05

    def px(p):
        p = np.asarray(p, np.float64)
        scale = (size - 2 * margin) / (2 * x_max)
        return (margin + (p[0] + x_max) * scale, size - margin - (p[1] + x_max) * scale)

    draw.rectangle([px((-x_max, x_max)), px((x_max, -x_max))], outline=ARENA, width=2)
    if trail is not None and len(trail) > 1:
        draw.line([px(p) for p in trail], fill=TRAIL, width=2)
    target = np.asarray(target, np.float64)
    tx, ty = px(target[:2])
    r = size * 0.035
    draw.ellipse([tx - r, ty - r, tx + r, ty + r], outline=TARGET, width=3)
    if target.shape[0] >= 4:
        hx, hy = px(target[:2] + 0.3 * target[2:4])
        draw.line([(tx, ty), (hx, hy)], fill=TARGET, width=2)
    ax, ay = px(pos)
    r = size * 0.025
    draw.ellipse([ax - r, ay - r, ax + r, ay + r], fill=AGENT)
    return np.asarray(img, np.uint8)
