"""The colours every picture of a scene uses, the markers' and render's alike: a distinct colour per component,
greyed for what never moves (fixed components, planes). No ROS: a picture needs no message packages."""
from __future__ import annotations

import colorsys

import numpy as np

PLANE_RGBA = (0.7, 0.7, 0.7, 0.5)
FIXED_GREY, FIXED_TINT = 0.6, 0.35  # a fixed component: its colour, 35 % of it mixed into grey 0.6

# tab10 without its grey (grey marks what never moves: fixed components, planes)
_PALETTE = [(0.12, 0.47, 0.71), (1.00, 0.50, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16),
            (0.58, 0.40, 0.74), (0.55, 0.34, 0.29), (0.89, 0.47, 0.76),
            (0.74, 0.74, 0.13), (0.09, 0.75, 0.81)]


def component_colors(n: int) -> np.ndarray:
    """(n, 3) RGB in [0, 1]: a distinct colour per component index, the same in every run (tab10 without
    grey, then golden-ratio hues)."""
    out = np.empty((n, 3))
    for c in range(n):  # per component, not per atom
        if c < len(_PALETTE):
            out[c] = _PALETTE[c]
        else:
            out[c] = colorsys.hsv_to_rgb((c * 0.618033988749895) % 1.0, 0.65, 0.9)
    return out


def greyed(rgb: np.ndarray) -> np.ndarray:
    """A fixed component's colour: FIXED_TINT of its own mixed into grey FIXED_GREY."""
    return FIXED_TINT * rgb + (1.0 - FIXED_TINT) * FIXED_GREY


def marker_colors(model) -> np.ndarray:
    """(C, 3) the markers' colour of each component: component_colors, greyed for fixed components."""
    rgb = component_colors(len(model.components))
    fixed = model.fixed_components()
    rgb[fixed] = greyed(rgb[fixed])
    return rgb
