"""The fixed colours of `mapdata show` pictures (RGB), one per class for GT and for predictions.

GT uses the MapTR-family convention (divider orange, ped_crossing blue, boundary green), and
purple for the optional centerline (class 3); predictions use a darker shade of the same hue,
so a picture with both reads class by colour and GT vs prediction by shade and line style
(solid vs dashed). No two colours below are equal, and none equals a colour that
anti-aliasing or the mask tint can make, so the presence of a
class in a picture can be checked by exact colour.
"""

from __future__ import annotations

from mapdata.types import MapClass

Colour = tuple[int, int, int]

GT_COLOURS: dict[MapClass, Colour] = {
    MapClass.DIVIDER: (255, 140, 0),
    MapClass.PED_CROSSING: (30, 100, 235),
    MapClass.BOUNDARY: (0, 165, 70),
    MapClass.CENTERLINE: (150, 50, 210),
}
PRED_COLOURS: dict[MapClass, Colour] = {
    MapClass.DIVIDER: (150, 70, 0),
    MapClass.PED_CROSSING: (20, 40, 140),
    MapClass.BOUNDARY: (0, 85, 30),
    MapClass.CENTERLINE: (80, 20, 120),
}
# Tint of a one-channel (merged) mask, which has no class.
MERGED_MASK_COLOUR: Colour = (120, 120, 120)
MASK_ALPHA = 0.3

BACKGROUND: Colour = (255, 255, 255)
GRID: Colour = (228, 228, 228)
ROI_FRAME: Colour = (60, 60, 60)
EGO: Colour = (90, 90, 90)
INK: Colour = (25, 25, 25)  # text, marker outlines and the resampled points


def tinted(colour: Colour, alpha: float = MASK_ALPHA) -> Colour:
    """The colour of a mask pixel of `colour` over the background."""
    r, g, b = (
        round(base * (1 - alpha) + c * alpha) for base, c in zip(BACKGROUND, colour, strict=True)
    )
    return (r, g, b)
