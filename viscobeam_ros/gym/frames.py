"""Frames of the bent link for videos, drawn with numpy into an RGB array (docs/gym.md).

Top view: the hub at the centre, the link along its angle with its transverse deflection
at the finite-difference nodes (magnified :data:`DEFLECTION_SCALE` times, so that the
bending shows), the reference as a thin line.  numpy only (no matplotlib: a frame costs
about a millisecond).
"""

from __future__ import annotations

import numpy as np

from ..model.system import ArmSystem

#: Side of a frame, pixels.
FRAME_SIZE = 256
#: The link's length fills this fraction of the frame's half width.
REACH = 0.75
#: Magnification of the transverse deflection in the picture (a 10 cm tip deflection of the
#: soft arm at full voltage then still fits the frame).
DEFLECTION_SCALE = 2.0
#: Points drawn per pixel of a segment's length (no gaps).
POINTS_PER_PIXEL = 2
BACKGROUND, LINK, HUB, REFERENCE = (255, 255, 255), (20, 60, 160), (40, 40, 40), (200, 60, 40)
#: Half widths of the drawn strokes, pixels.
LINK_HALF_WIDTH, REFERENCE_HALF_WIDTH, HUB_RADIUS = 2, 0, 6


def _stroke(frame: np.ndarray, points: np.ndarray, color: tuple[int, int, int],
            half_width: int) -> None:
    """Draw the polyline ``points`` (pixel coordinates, shape (k, 2)) into ``frame``."""
    starts, ends = points[:-1], points[1:]
    lengths = np.linalg.norm(ends - starts, axis=1)
    count = max(2, int(POINTS_PER_PIXEL * lengths.max()) + 2)
    s = np.linspace(0.0, 1.0, count)[None, :, None]
    dense = (starts[:, None, :] + s * (ends - starts)[:, None, :]).reshape(-1, 2)
    pixels = np.rint(dense).astype(int)
    size = frame.shape[0]
    for dx in range(-half_width, half_width + 1):
        for dy in range(-half_width, half_width + 1):
            p = pixels + (dx, dy)
            inside = (p >= 0).all(axis=1) & (p < size).all(axis=1)
            frame[p[inside, 1], p[inside, 0]] = color


def draw_arm(system: ArmSystem, x: np.ndarray, reference: float) -> np.ndarray:
    """A frame (uint8, FRAME_SIZE x FRAME_SIZE x 3) of the arm in state ``x`` with the
    reference angle ``reference`` (rad)."""
    beam, lay = system.beam, system.layout
    theta = float(x[lay.theta])
    nodes = np.concatenate(([0.0], beam.x))
    w = np.concatenate(([0.0], x[lay.w])) * DEFLECTION_SCALE
    reach = float(nodes[-1])
    scale = REACH * (FRAME_SIZE / 2) / reach
    c, s = np.cos(theta), np.sin(theta)
    # along the link and across it, then y up (image rows grow downwards)
    px = FRAME_SIZE / 2 + scale * (nodes * c - w * s)
    py = FRAME_SIZE / 2 - scale * (nodes * s + w * c)
    frame = np.empty((FRAME_SIZE, FRAME_SIZE, 3), dtype=np.uint8)
    frame[:] = BACKGROUND
    centre = FRAME_SIZE / 2
    ref = np.array([[centre, centre], [centre + scale * reach * np.cos(reference),
                                       centre - scale * reach * np.sin(reference)]])
    _stroke(frame, ref, REFERENCE, REFERENCE_HALF_WIDTH)
    _stroke(frame, np.column_stack([px, py]), LINK, LINK_HALF_WIDTH)
    yy, xx = np.mgrid[:FRAME_SIZE, :FRAME_SIZE]
    frame[(xx - centre) ** 2 + (yy - centre) ** 2 <= HUB_RADIUS ** 2] = HUB
    return frame
