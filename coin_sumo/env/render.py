"""Top-down RGB frames of an episode: lanes from the network, vehicles coloured by state."""
from __future__ import annotations

import numpy as np

COLOURS = {
    "road": (200, 200, 200),
    "ground": (245, 245, 240),
    "agent": (40, 90, 200),
    "collision": (200, 30, 30),
    "off_road": (240, 150, 20),
    "background": (110, 110, 110),  # SUMO-driven vehicles (mixed traffic)
}
MAX_PIXELS = 640


def render_frame(env) -> np.ndarray:
    """[H, W, 3] uint8 image of the scene now; the drivable area comes from the network raster."""
    geo = env.geo
    stride = max(1, int(np.ceil(max(geo.raster.shape) / MAX_PIXELS)))
    road = geo.raster[::stride, ::stride] != 0
    img = np.empty(road.shape + (3,), np.uint8)
    img[:] = COLOURS["ground"]
    img[road] = COLOURS["road"]
    px = geo.cell * stride
    table = env.vehicle_table()
    for k in range(len(table["x"])):
        colour = COLOURS["agent"] if table["kind"][k] == 1 else COLOURS[table["wreck_outcome"][k] or "collision"]
        _fill_box(img, table["x"][k], table["y"][k], table["heading"][k], env.hl[0], env.hw[0], geo.origin, px, colour)
    if env.config.background:
        bg = env.background_table()
        for k in range(len(bg["x"])):
            _fill_box(img, bg["x"][k], bg["y"][k], bg["heading"][k], env.hl[0], env.hw[0], geo.origin, px,
                      COLOURS["background"])
    return img[::-1].copy()  # north up


def _fill_box(img, x, y, h, hl, hw, origin, px, colour) -> None:
    r = np.hypot(hl, hw)
    lo = np.floor((np.array([x - r, y - r]) - origin) / px).astype(int)
    hi = np.ceil((np.array([x + r, y + r]) - origin) / px).astype(int)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, (img.shape[1], img.shape[0]))
    if np.any(hi <= lo):
        return
    xs = origin[0] + (np.arange(lo[0], hi[0]) + 0.5) * px
    ys = origin[1] + (np.arange(lo[1], hi[1]) + 0.5) * px
    gx, gy = np.meshgrid(xs - x, ys - y)
    c, s = np.cos(h), np.sin(h)
    inside = (np.abs(gx * c + gy * s) <= hl) & (np.abs(-gx * s + gy * c) <= hw)
    img[lo[1]:hi[1], lo[0]:hi[0]][inside] = colour


class DisplayError(RuntimeError):
    """render mode "human" asked for where no window can be opened (no display)."""


NO_DISPLAY = ("render mode 'human' needs a display to open a window in, and {why}; use render_mode='rgb_array' "
              "and show or save the frames yourself, or run under a display (an X server, Wayland, or xvfb-run)")


def check_display() -> None:
    """Raise DisplayError where a window cannot be opened: on Linux without $DISPLAY or $WAYLAND_DISPLAY."""
    import os
    import sys

    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise DisplayError(NO_DISPLAY.format(why="neither $DISPLAY nor $WAYLAND_DISPLAY is set"))


class HumanWindow:
    """A Tk window showing the latest frame (tkinter is in the standard library; Tk reads PPM data itself)."""

    def __init__(self, title: str):
        check_display()
        import tkinter

        try:
            self.root = tkinter.Tk()
        except tkinter.TclError as exc:
            raise DisplayError(NO_DISPLAY.format(why=f"Tk could not open one ({exc})")) from None
        self.root.title(title)
        self.label = tkinter.Label(self.root)
        self.label.pack()
        self._photo = None

    def show(self, frame: np.ndarray) -> None:
        import tkinter

        h, w = frame.shape[:2]
        ppm = f"P6 {w} {h} 255 ".encode() + np.ascontiguousarray(frame, np.uint8).tobytes()
        self._photo = tkinter.PhotoImage(data=ppm, format="PPM")  # kept: Tk shows it only while referenced
        self.label.configure(image=self._photo)
        self.root.update()

    def close(self) -> None:
        try:
            self.root.destroy()
        except Exception:  # the user closed the window already
            pass
