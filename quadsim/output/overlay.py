"""Text burned into video frames with Pillow (``mujoco.Renderer`` draws no text)."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw, ImageFont


def _load_font(size: int) -> tuple[ImageFont.ImageFont | ImageFont.FreeTypeFont, str]:
    """DejaVu Sans Bold with a real arrow where installed, else Pillow's own font and '->'."""
    try:
        return ImageFont.truetype("DejaVuSans-Bold.ttf", size), "→"
    except OSError:
        return ImageFont.load_default(size), "->"


class Overlay:
    """Text burned into frames with Pillow (mujoco.Renderer draws no text): white with a black outline."""

    def __init__(self, height: int):
        self.size = max(12, round(height / 30))
        self.font, self.arrow = _load_font(self.size)

    def draw(self, pixels: np.ndarray, lines: list[tuple], labels: list[tuple]) -> np.ndarray:
        """``pixels`` with ``lines`` (text, colour) top left and ``labels`` (text, pixel x y, colour) beside points."""
        image = Image.fromarray(pixels)
        draw = ImageDraw.Draw(image)
        style = dict(font=self.font, stroke_width=max(1, self.size // 8), stroke_fill=(0, 0, 0))
        margin = self.size // 2
        for j, (text, fill) in enumerate(lines):
            draw.text((margin, margin + j * round(1.3 * self.size)), text, fill=fill, **style)
        for text, (x, y), fill in labels:
            draw.text((x + self.size // 2, y - self.size // 2), text, fill=fill, anchor="lb", **style)
        return np.asarray(image)
