"""Figures from panels (PIL only): a grid of images with a title over each column and, under
each panel that is a colour map, a colour bar labelled with its range.

The colour map is bayesdepth's (bayesdepth-eval's io::png::colormap: the same six stops,
linear between them), so that a panel coloured here and a `*_color.png` of the CLI read the
same.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw, ImageFont

STOPS = np.array([
    [0.19, 0.07, 0.33],
    [0.23, 0.32, 0.55],
    [0.13, 0.53, 0.55],
    [0.20, 0.71, 0.42],
    [0.64, 0.84, 0.20],
    [0.99, 0.91, 0.15],
])


def colormap(t: np.ndarray) -> np.ndarray:
    """u8 RGB of t in [0, 1] (clamped; non-finite values get the low end)."""
    t = np.where(np.isfinite(t), np.clip(t, 0.0, 1.0), 0.0)
    x = t * (len(STOPS) - 1)
    i = np.minimum(x.astype(int), len(STOPS) - 2)
    f = (x - i)[..., None]
    rgb = STOPS[i] * (1 - f) + STOPS[i + 1] * f
    return np.round(rgb * 255).astype(np.uint8)


def colorize(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    span = hi - lo if hi > lo else 1.0
    return colormap((values - lo) / span)


class Panel:
    """An RGB image, and for a colour map the (lo, hi) it spans and the unit."""

    def __init__(self, rgb: np.ndarray, lo: float | None = None, hi: float | None = None, unit: str = ""):
        self.rgb, self.lo, self.hi, self.unit = rgb, lo, hi, unit


def _font(size: int):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1 has one size only
        return ImageFont.load_default()


def grid(rows: list[list[Panel]], titles: list[str], scale: int = 2, row_labels: list[str] | None = None) -> Image.Image:
    """rows[r][c] panels (all the same size) under titles[c]; each colour map gets a bar."""
    h, w = rows[0][0].rgb.shape[:2]
    pw, ph = w * scale, h * scale
    pad, title_h, bar_h, label_w = 8, 26, 30, (110 if row_labels else 0)
    font, small = _font(15), _font(12)
    width = label_w + len(titles) * (pw + pad) + pad
    height = title_h + len(rows) * (ph + bar_h + pad) + pad
    fig = Image.new("RGB", (width, height), (255, 255, 255))
    draw = ImageDraw.Draw(fig)
    for c, title in enumerate(titles):
        draw.text((label_w + pad + c * (pw + pad), 6), title, fill=(20, 20, 20), font=font)
    for r, row in enumerate(rows):
        y = title_h + r * (ph + bar_h + pad)
        if row_labels:
            draw.text((pad, y + ph // 2 - 8), row_labels[r], fill=(20, 20, 20), font=small)
        for c, panel in enumerate(row):
            x = label_w + pad + c * (pw + pad)
            fig.paste(Image.fromarray(panel.rgb).resize((pw, ph), Image.NEAREST), (x, y))
            if panel.lo is None:
                continue
            bar = colormap(np.linspace(0, 1, pw - 90))[None].repeat(8, axis=0)
            fig.paste(Image.fromarray(bar), (x + 45, y + ph + 6))
            draw.text((x, y + ph + 4), f"{panel.lo:.2f}", fill=(40, 40, 40), font=small)
            draw.text((x + pw - 42, y + ph + 4), f"{panel.hi:.2f}", fill=(40, 40, 40), font=small)
            if panel.unit:
                draw.text((x + pw // 2 - 6, y + ph + 15), panel.unit, fill=(40, 40, 40), font=small)
    return fig


def outline(rgb: np.ndarray, mask: np.ndarray, color=(255, 255, 255)) -> np.ndarray:
    """rgb with the boundary pixels of mask drawn in color."""
    m = mask.astype(bool)
    edge = m & ~(np.roll(m, 1, 0) & np.roll(m, -1, 0) & np.roll(m, 1, 1) & np.roll(m, -1, 1))
    out = rgb.copy()
    out[edge] = color
    return out
