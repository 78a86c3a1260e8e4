"""Draw a :class:`~hitab_dsl.notebook.scene.Scene` on an ipycanvas ``Canvas``.

One frame is a batch of canvas commands sent at once (``hold_canvas``): the world's extent is
fitted into the canvas (y pointing up, as in the world figures), boxes and agents go in
vectorised calls, the agents being trained get an amber ring. What is drawn is decided in the
scene (:func:`~hitab_dsl.notebook.scene.scene_of`, tested without a browser); this module only
places it in pixels (:class:`Transform`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hitab_dsl.notebook.scene import MARK, Scene, triangle

MARGIN = 8  # pixels around the world


def rgb(color: str) -> tuple[int, int, int]:
    """``"#1f77b4"`` -> ``(31, 119, 180)``."""
    value = color.lstrip("#")
    return int(value[0:2], 16), int(value[2:4], 16), int(value[4:6], 16)


class Transform:
    """World coordinates -> canvas pixels for a scene drawn into ``width`` x ``height``."""

    def __init__(self, scene: Scene, width: int, height: int) -> None:
        usable_w, usable_h = width - 2 * MARGIN, height - 2 * MARGIN - 18  # 18: the title
        self.scale = min(usable_w / scene.width, usable_h / scene.height)
        self.x0 = MARGIN + (usable_w - scene.width * self.scale) / 2
        self.y0 = height - MARGIN  # pixel row of world y = 0

    def x(self, value: Any) -> Any:
        return self.x0 + np.asarray(value, dtype=float) * self.scale

    def y(self, value: Any) -> Any:
        return self.y0 - np.asarray(value, dtype=float) * self.scale

    def length(self, value: Any) -> Any:
        return np.asarray(value, dtype=float) * self.scale


def draw_scene(canvas: Any, scene: Scene) -> None:
    """Draw ``scene`` on the ipycanvas ``canvas`` (cleared first), in one batch."""
    from ipycanvas import hold_canvas

    width, height = int(canvas.width), int(canvas.height)
    t = Transform(scene, width, height)
    with hold_canvas():  # every command of the frame in one message
        canvas.clear()
        canvas.fill_style = "#ffffff"
        canvas.fill_rect(0, 0, width, height)
        for rect in scene.rects:
            x, y = float(t.x(rect.x0)), float(t.y(rect.y1))
            w, h = float(t.length(rect.x1 - rect.x0)), float(t.length(rect.y1 - rect.y0))
            if rect.fill:
                canvas.fill_style = rect.fill
                canvas.fill_rect(x, y, w, h)
            if rect.edge:
                canvas.stroke_style = rect.edge
                canvas.line_width = 2 if rect.kind == "arena" else 1
                canvas.stroke_rect(x, y, w, h)
        filled = [d for d in scene.discs if d.fill]
        if filled:
            canvas.fill_styled_circles(t.x([d.x for d in filled]), t.y([d.y for d in filled]),
                                       np.maximum(t.length([d.radius for d in filled]), 1.5),
                                       color=np.array([rgb(d.fill) for d in filled]))
        canvas.line_width = 1
        for disc in scene.discs:
            if disc.edge:
                canvas.stroke_style = disc.edge
                canvas.global_alpha = 0.5 if disc.kind == "sight" else 1.0
                canvas.set_line_dash([4, 4] if disc.kind in ("deposit", "sight") else [])
                canvas.stroke_circle(float(t.x(disc.x)), float(t.y(disc.y)),
                                     max(float(t.length(disc.radius)), 1.5))
        canvas.global_alpha = 1.0
        canvas.set_line_dash([])
        agents = scene.agents
        if agents is not None and len(agents.position):
            colors = np.array([rgb(c) for c in agents.colors])
            px, py = t.x(agents.position[:, 0]), t.y(agents.position[:, 1])
            size = max(float(t.length(agents.size)), 4.0)
            if agents.shape == "disc":
                canvas.fill_styled_circles(px, py, np.full(len(px), size), color=colors)
                tips_x = px + size * np.cos(agents.heading)
                tips_y = py - size * np.sin(agents.heading)
                canvas.stroke_style = "#000000"
                canvas.line_width = 2
                canvas.stroke_line_segments(np.stack([np.column_stack([px, py]),
                                                      np.column_stack([tips_x, tips_y])],
                                                     axis=1))
            else:
                # Pixel y points down: mirror the heading so the nose points the world's way.
                shapes = np.stack([triangle(float(x), float(y), -float(h), size)
                                   for x, y, h in zip(px, py, agents.heading)])
                canvas.fill_styled_polygons(shapes, color=colors)
            marked = np.flatnonzero(agents.marked)
            if len(marked):
                canvas.stroke_style = MARK
                canvas.line_width = 2.5
                canvas.stroke_circles(px[marked], py[marked],
                                      np.full(len(marked), size * 1.1 + 3))
        canvas.fill_style = "#000000"
        canvas.font = "13px sans-serif"
        canvas.text_baseline = "top"
        canvas.fill_text(scene.title, MARGIN, 2)


__all__ = ["MARGIN", "Transform", "draw_scene", "rgb"]
