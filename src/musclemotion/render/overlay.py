"""Text and legend drawn into rendered frames (numpy arrays), with Pillow.

Only small regions are touched per frame: a caption box top left (take name, time in
seconds, mocap frame) and, when colouring by a value, a colour bar bottom right, which
is drawn once and pasted into every frame.
"""

from __future__ import annotations

import numpy as np

from .colours import ACTIVATION_MAP, SKIN_CORRECTION_MAP, STRAIN_MAP, colour_map


def _font(size: int):
    from PIL import ImageFont
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: bitmap font, one size
        return ImageFont.load_default()


def _text_mask(text: str, font, pad: int) -> np.ndarray:
    """``[h, w]`` float32 coverage (0..1) of ``text`` with ``pad`` pixels around."""
    from PIL import Image, ImageDraw
    x0, y0, x1, y1 = font.getbbox(text)
    w, h = int(x1 - min(x0, 0)) + 2 * pad, int(y1 - min(y0, 0)) + 2 * pad
    im = Image.new("L", (max(w, 1), max(h, 1)), 0)
    ImageDraw.Draw(im).text((pad - min(x0, 0), pad - min(y0, 0)), text, fill=255, font=font)
    return np.asarray(im, dtype=np.float32) / 255.0


class GlyphCache:
    """Coverage masks of single characters, rendered once by Pillow and laid side by side
    by their advances: a caption changes every frame, and rasterising its text with
    FreeType each time cost about 1 ms a frame (0.2 ms from here).  Matches Pillow's own
    rendering of the line (its basic layout, no kerning, as for its default font) to
    within 0.1 of coverage, exactly at most sizes (checked in the tests)."""

    def __init__(self, font) -> None:
        self.font = font
        ascent, descent = font.getmetrics()
        self.height = ascent + descent
        self._glyphs: dict[str, tuple[np.ndarray, int, float, int, int]] = {}

    def _glyph(self, ch: str) -> tuple[np.ndarray, int, float, int, int]:
        """(mask ``[height, w]`` from the ascender down, x offset of the mask from the pen,
        advance in pixels, top and bottom of the ink from the ascender) of ``ch``."""
        g = self._glyphs.get(ch)
        if g is None:
            from PIL import Image, ImageDraw
            x0, y0, x1, y1 = self.font.getbbox(ch)
            left = min(int(np.floor(x0)), 0)
            w = max(int(np.ceil(x1)) - left, 1)
            im = Image.new("L", (w, self.height), 0)
            ImageDraw.Draw(im).text((-left, 0), ch, fill=255, font=self.font)
            g = (np.asarray(im, dtype=np.float32) / 255.0, left,
                 float(self.font.getlength(ch)), int(y0), int(y1))
            self._glyphs[ch] = g
        return g

    def mask(self, text: str, pad: int) -> np.ndarray:
        """``[h, w]`` float32 coverage (0..1) of ``text`` with ``pad`` pixels around: the
        same box and placement as :func:`_text_mask`."""
        placed, pen, top, bottom = [], 0.0, 0, 1
        for m, left, adv, y0, y1 in (self._glyph(c) for c in text):
            placed.append((int(round(pen)) + left, m))
            pen += adv
            if y1 > y0:                             # blanks have no ink
                top, bottom = min(top, y0), max(bottom, y1)
        if bottom == 1 and top == 0 and text:       # no ink at all: Pillow's own box
            return _text_mask(text, self.font, pad)
        x_lo = min([0] + [x for x, _ in placed])
        x_hi = max([1] + [x + m.shape[1] for x, m in placed])
        out = np.zeros((bottom - top + 2 * pad, x_hi - x_lo + 2 * pad), np.float32)
        rows = min(self.height, bottom)             # glyph rows (from the ascender) kept
        for x, m in placed:
            c = pad + x - x_lo
            dst = out[pad - top:pad - top + rows, c:c + m.shape[1]]
            np.maximum(dst, m[:rows], out=dst)
        return out


def _paste_box(img: np.ndarray, mask: np.ndarray, x: int, y: int,
               text_rgb: tuple[int, int, int] = (255, 255, 255), box_dim: float = 0.45) -> None:
    """Darken a box at (x, y) by ``box_dim`` and draw ``mask`` into it, in place."""
    h = min(mask.shape[0], img.shape[0] - y)
    w = min(mask.shape[1], img.shape[1] - x)
    if h <= 0 or w <= 0:
        return
    region = img[y:y + h, x:x + w].astype(np.float32) * (1.0 - box_dim)
    m = mask[:h, :w, None]
    region = region * (1.0 - m) + np.asarray(text_rgb, np.float32) * m
    img[y:y + h, x:x + w] = np.clip(region + 0.5, 0, 255).astype(np.uint8)


class Overlay:
    """Draws the caption and legend into ``[H, W, 3]`` uint8 frames.

    ``title`` is the take name; ``legend`` is ``None``, ``("activation", 0, 1)``,
    ``("strain", -r, r)`` (dimensionless) or ``("skin-correction", -r, r)`` (mm);
    ``caption`` turns the take/time/frame text on.
    """

    def __init__(self, width: int, height: int, title: str = "", *,
                 legend: tuple[str, float, float] | None = None, caption: bool = True) -> None:
        self.width, self.height, self.title = width, height, title
        self.caption = caption
        self.size = max(10, round(height / 36))
        self.pad = max(3, self.size // 3)
        self._font = _font(self.size) if (caption or legend) else None
        self._glyphs = GlyphCache(self._font) if caption else None
        self._legend = self._make_legend(*legend) if legend else None

    def _make_legend(self, name: str, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
        """The colour bar as (rgb [h, w, 3] float32, alpha [h, w] float32)."""
        bar_w, bar_h = max(60, self.width // 5), max(8, self.size * 2 // 3)
        vals = np.linspace(0.0, 1.0, bar_w)
        if name == "activation":
            rgb = colour_map(ACTIVATION_MAP, vals)
            label = f"activation  {lo:g} .. {hi:g}"
        elif name == "skin-correction":
            rgb = colour_map(SKIN_CORRECTION_MAP, 2.0 * vals - 1.0)
            label = f"skin correction  {lo:+.0f} mm (in) .. {hi:+.0f} mm (out)"
        else:
            rgb = colour_map(STRAIN_MAP, 2.0 * vals - 1.0)
            label = f"strain  {lo:+.2f} (short) .. {hi:+.2f} (long)"
        mask = _text_mask(label, self._font, self.pad)
        w = max(bar_w + 2 * self.pad, mask.shape[1])
        h = mask.shape[0] + bar_h + self.pad
        out = np.zeros((h, w, 3), np.float32)
        alpha = np.full((h, w), 0.45, np.float32)     # darkened box
        out[:mask.shape[0], :mask.shape[1]] = 255.0 * mask[..., None]
        alpha[:mask.shape[0], :mask.shape[1]] = np.maximum(0.45, mask)
        y0, x0 = mask.shape[0], self.pad
        out[y0:y0 + bar_h, x0:x0 + bar_w] = 255.0 * rgb[None]
        alpha[y0:y0 + bar_h, x0:x0 + bar_w] = 1.0
        return out, alpha

    def apply(self, img: np.ndarray, time_s: float, frame_number: float) -> np.ndarray:
        """Draw into ``img`` (``[H, W, 3]`` RGB or ``[H, W, 4]`` RGBA uint8, in place; an
        alpha channel is left alone) and return it: caption with ``time_s`` seconds and
        mocap ``frame_number``, and the legend."""
        out, img = img, img[..., :3]
        if self.caption:
            fn = float(frame_number)
            ftxt = f"{fn:.0f}" if abs(fn - round(fn)) < 1e-6 else f"{fn:.1f}"
            parts = [self.title] if self.title else []
            parts += [f"{time_s:7.2f} s", f"AMC frame {ftxt}"]
            mask = self._glyphs.mask("   ".join(parts), self.pad)
            _paste_box(img, mask, self.pad, self.pad)
        if self._legend is not None:
            rgb, alpha = self._legend
            h, w = alpha.shape
            y, x = self.height - h - self.pad, self.width - w - self.pad
            if y >= 0 and x >= 0:
                region = img[y:y + h, x:x + w].astype(np.float32)
                a = alpha[..., None]
                region = region * (1.0 - a) + rgb * a
                img[y:y + h, x:x + w] = np.clip(region + 0.5, 0, 255).astype(np.uint8)
        return out
