"""RGB frames of the quarter-car for ``render_mode="rgb_array"``.

Left: the rail (grey beam, its vertical position shown in mm), the
electromagnet (blue) hanging under it with the air gap drawn to an exaggerated
scale (1 mm = 8 px), and the figures of the moment. Right: a strip chart of the
last second of true (black) and measured (orange) gap. Active sensor faults
are listed in red. Drawing uses Pillow and happens only when ``render()`` is
called, never in ``step()``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["render_frame", "WIDTH", "HEIGHT"]

WIDTH, HEIGHT = 640, 360
_PX_PER_MM = 8.0


def render_frame(
    *,
    time: float,
    gap: float,
    G_o: float,
    rail_z: float,
    flux: float,
    current: float,
    voltage: float,
    sensor_names: Sequence[str],
    fault_types: Sequence[str],
    history: Sequence[tuple[float, float, float]],
    terminated: bool,
    gap_limits: tuple[float, float],
) -> np.ndarray:
    """Draw one frame and return it as a ``(HEIGHT, WIDTH, 3)`` uint8 array."""
    try:
        from PIL import Image, ImageDraw
    except ImportError as exc:  # pragma: no cover - pillow is a core dependency
        raise ImportError("rendering needs Pillow: pip install pillow") from exc

    img = Image.new("RGB", (WIDTH, HEIGHT), (250, 250, 250))
    d = ImageDraw.Draw(img)
    # --- rail and magnet --------------------------------------------------
    rail_y = 70
    d.rectangle([30, rail_y - 30, 290, rail_y], fill=(120, 120, 120))
    d.text((35, rail_y - 26), f"rail  z_t = {rail_z * 1e3:+8.2f} mm", fill=(255, 255, 255))
    gap_mm = gap * 1e3 if np.isfinite(gap) else 0.0
    gap_px = float(np.clip(gap_mm, 0.0, 40.0)) * _PX_PER_MM
    top = rail_y + gap_px
    d.rectangle([80, top, 240, top + 50], fill=(40, 90, 200))
    d.text((95, top + 18), "electromagnet", fill=(255, 255, 255))
    nominal_y = rail_y + G_o * 1e3 * _PX_PER_MM
    d.line([20, nominal_y, 300, nominal_y], fill=(0, 160, 0), width=1)
    d.text((250, nominal_y + 2), "G_o", fill=(0, 140, 0))
    d.line([260, rail_y, 260, top], fill=(200, 0, 0), width=2)
    # --- figures --------------------------------------------------------------
    lines = [
        f"t = {time:7.3f} s",
        f"gap = {gap_mm:7.3f} mm  (G_o {G_o * 1e3:.1f})",
        f"B = {flux:6.3f} T   I = {current:6.2f} A",
        f"u = {voltage:7.1f} V",
    ]
    for k, text in enumerate(lines):
        d.text((20, HEIGHT - 90 + 16 * k), text, fill=(0, 0, 0))
    faults = [f"{s}: {f}" for s, f in zip(sensor_names, fault_types, strict=False) if f != "none"]
    d.text((330, HEIGHT - 58), "faults: " + (", ".join(faults) if faults else "none"),
           fill=(200, 0, 0) if faults else (0, 120, 0))
    if terminated:
        d.text((330, HEIGHT - 40), "SUSPENSION LOST", fill=(200, 0, 0))
    # --- strip chart ----------------------------------------------------------
    x0, y0, x1, y1 = 330, 20, 620, 260
    d.rectangle([x0, y0, x1, y1], outline=(0, 0, 0))
    d.text((x0 + 4, y0 + 4), "gap, G_o +/- 10 mm, last 1 s: true (black), measured (orange)",
           fill=(0, 0, 0))
    if history:
        h = np.asarray(history[-1000:], dtype=np.float64)
        t = h[:, 0]
        lo_mm = max(gap_limits[0] * 1e3, G_o * 1e3 - 10.0)
        hi_mm = min(gap_limits[1] * 1e3, G_o * 1e3 + 10.0)
        span_t = max(t[-1] - t[0], 1e-9)

        def to_px(tt, g):
            gy = np.clip(np.nan_to_num(g * 1e3, nan=lo_mm), lo_mm, hi_mm)
            px = x0 + (tt - t[0]) / span_t * (x1 - x0)
            py = y1 - (gy - lo_mm) / (hi_mm - lo_mm) * (y1 - y0)
            return list(zip(px.tolist(), py.tolist(), strict=False))

        gy0 = y1 - (G_o * 1e3 - lo_mm) / (hi_mm - lo_mm) * (y1 - y0)
        d.line([x0, gy0, x1, gy0], fill=(0, 160, 0))
        if len(h) > 1:
            d.line(to_px(t, h[:, 2]), fill=(240, 140, 0), width=1)
            d.line(to_px(t, h[:, 1]), fill=(0, 0, 0), width=2)
    return np.asarray(img, dtype=np.uint8)
