"""CarRacing-v3 drawn straight at the observation's resolution: the same physics, rewards and track, other pixels.

Stock CarRacing draws every observation on a 1000x800 window and shrinks it to 96x96 with pygame's
smoothscale, an area average: ~87 window pixels for each pixel kept, and 98% of a step in drawing.
This env (renderer `fast`) draws the same scene, in the same order and colours, straight onto a canvas
`SUPERSAMPLE` times the observation's size with OpenCV's sub-pixel polygon fill, and area-averages it
down (an exact box filter at an integer ratio: the anti-aliasing). The indicator bar, axis-aligned
rectangles and the score text, is drawn on a numpy strip at the window's own resolution and area-resized,
so its values (what `observation.state` holds) look as in stock frames.

Only `state_pixels` (the observation) is drawn this way; `rgb_array` / `human` frames (videos) are
the pixel-identical `ExactCarRacing`'s. Everything that is not drawing is gymnasium's own code, inherited
unchanged: physics, rewards, termination, info and seeding are identical to CarRacing-v3
(tests/test_lowres_renderer.py checks it over recorded drives), only the pixels differ
(scripts/bench_env.py --faithful measures by how much).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pygame
from gymnasium.envs.box2d.car_racing import SCALE, STATE_H, STATE_W, WINDOW_H, WINDOW_W, ZOOM

from ldt.env.exact_renderer import _FIELD, _N_GRASS, ExactCarRacing, drawn_mask, field_covers_window, near_window, to_screen

SUPERSAMPLE = 4   # canvas pixels per observation pixel along each axis
_SHIFT = 4        # OpenCV fixed-point bits: vertices at 1/16 of a canvas pixel
# The indicator bar: the bottom 5/40 of the window, rows [BAR_TOP, WINDOW_H) of the flipped window,
# which become observation rows [ROAD_ROWS, STATE_H) (700 / 800 x 96 = 84 exactly).
_BAR_TOP = WINDOW_H - 5 * WINDOW_H // 40
ROAD_ROWS = STATE_H * _BAR_TOP // WINDOW_H
# pygame's smoothscale truncates in each of its two passes: a flat area of value v comes out at max(v - 2, 0)
# (measured for every v, window -> 96x96 and strip -> 96x12); the area average here rounds, so take 2 too
_SMOOTHSCALE_LOSS = np.maximum(np.arange(256) - 2, 0).astype(np.uint8)


def halve(image: np.ndarray, factor: int) -> np.ndarray:
    """Area-average [H, W, C] down by `factor` (a power of two) in exact 2x2 steps: OpenCV's INTER_AREA
    has a fast path for 2x only (measured: 4x in one call is 3x slower than two 2x calls)."""
    while factor > 1:
        image = cv2.resize(image, (image.shape[1] // 2, image.shape[0] // 2), interpolation=cv2.INTER_AREA)
        factor //= 2
    return image


class LowResCarRacing(ExactCarRacing):
    """gymnasium's CarRacing whose observations are drawn at 4x their size, not at 1000x800."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        s = SUPERSAMPLE
        self._road_canvas = np.zeros((ROAD_ROWS * s, STATE_W * s, 3), dtype=np.uint8)
        self._bar_canvas = np.zeros(((STATE_H - ROAD_ROWS) * s, STATE_W * s, 3), dtype=np.uint8)
        # the score text's area weights: [window pixel, bar pixel], per axis
        self._text_weights = (_area_weights(WINDOW_W, STATE_W), _area_weights(WINDOW_H - _BAR_TOP, STATE_H - ROAD_ROWS))
        self._text_pixels: tuple[str, np.ndarray] | None = None  # (score text, its [12, 96, 3] average)
        self._fill: tuple[tuple, np.ndarray] | None = None
        # window (x, y) -> canvas: x scaled; y flipped (stock flips the window vertically), then scaled
        self._kx, self._ky = STATE_W * s / WINDOW_W, STATE_H * s / WINDOW_H

    def _render(self, mode: str):
        if mode != "state_pixels" or "t" not in self.__dict__ or self.car is None:
            return super()._render(mode)  # videos and the human window: the pixel-identical path
        zoom, trans, angle = self._camera()
        road = self._draw_road(zoom, trans, angle)                       # [84, 96, 3]
        bar = self._draw_bar()                                           # [12, 96, 3]
        return cv2.LUT(np.concatenate([road, bar]), _SMOOTHSCALE_LOSS)   # [96, 96, 3] uint8 RGB

    def _camera(self) -> tuple[float, tuple[float, float], float]:
        """The stock `_render`'s zoom, translation and angle (the zoom-in of the first second included)."""
        angle = -self.car.hull.angle
        zoom = 0.1 * SCALE * max(1 - self.t, 0) + ZOOM * SCALE * min(self.t, 1)
        scroll_x = -(self.car.hull.position[0]) * zoom
        scroll_y = -(self.car.hull.position[1]) * zoom
        trans = pygame.math.Vector2((scroll_x, scroll_y)).rotate_rad(angle)
        return zoom, (WINDOW_W / 2 + trans[0], WINDOW_H / 4 + trans[1]), angle

    def _to_canvas(self, screen: np.ndarray) -> np.ndarray:
        """[..., 2] window points (unflipped) -> [..., 2] int32 fixed-point canvas points.

        OpenCV puts integer coordinates at pixel centres, pygame's pixel i spans [i, i + 1): hence - 0.5."""
        out = np.empty(screen.shape, dtype=np.float64)
        out[..., 0] = screen[..., 0] * self._kx - 0.5
        out[..., 1] = (WINDOW_H - screen[..., 1]) * self._ky - 0.5
        return np.rint(out * (1 << _SHIFT)).astype(np.int32)

    def _draw_road(self, zoom, trans, angle) -> np.ndarray:
        """Playfield, grass, road and car in the stock order, area-averaged to [84, 96, 3]."""
        canvas = self._road_canvas
        bg = tuple(int(c) for c in self.bg_color)
        if field_covers_window(zoom, trans, angle):
            np.copyto(canvas, self._filled(bg))  # (a broadcast `canvas[:] = bg` is 100x slower)
        else:  # the zoom-in and the playfield's edge: black beyond the field square
            canvas.fill(0)
            cv2.fillConvexPoly(canvas, self._to_canvas(to_screen(_FIELD, zoom, trans, angle)), bg,
                               cv2.LINE_8, _SHIFT)
        verts, centres, reach, colors = self._polygons()
        near = np.flatnonzero(near_window(centres, reach, zoom, trans, angle))
        screen = to_screen(verts[near], zoom, trans, angle)          # [n, 4, 2]
        keep = drawn_mask(screen)                                     # what stock would draw and is seen
        index, pts = near[keep], self._to_canvas(screen[keep])
        grass = index < _N_GRASS
        if grass.any():  # the patches never overlap: one fill for all of them
            cv2.fillPoly(canvas, list(pts[grass]), tuple(int(c) for c in self.grass_color), cv2.LINE_8, _SHIFT)
        tiles = index[~grass] - _N_GRASS
        if len(tiles):
            # tile colours are arrays the contact listener edits in place: read them every frame
            tile_colors = np.array([colors[i] for i in tiles.tolist()]).astype(int).tolist()
            for p, color in zip(pts[~grass], tile_colors):  # tiles overlap at bends: in order, one by one
                cv2.fillConvexPoly(canvas, p, color, cv2.LINE_8, _SHIFT)
        car, counts, car_colors = self._car_polygons(zoom, trans, angle)
        car, start = self._to_canvas(car), 0
        for n, color in zip(counts, car_colors):
            cv2.fillConvexPoly(canvas, car[start:start + n], tuple(color), cv2.LINE_8, _SHIFT)
            start += n
        return halve(canvas, SUPERSAMPLE)

    def _filled(self, color: tuple) -> np.ndarray:
        """A canvas-sized array of one colour, kept for the next frame."""
        if self._fill is None or self._fill[0] != color:
            self._fill = (color, np.full_like(self._road_canvas, 0) + np.array(color, dtype=np.uint8))
        return self._fill[1]

    def _draw_bar(self) -> np.ndarray:
        """The stock `_render_indicators` + score, area-averaged to [12, 96, 3].

        The indicators are axis-aligned rectangles of whole window pixels (pygame fills both edges): they
        are painted by slicing a canvas 4x the bar's size and halved like the road. The score text (on
        black, left of every indicator) is area-averaged once per value and added. Bars taller than the
        strip (a speed over 200: rare) are cut at its top."""
        canvas = self._bar_canvas
        canvas.fill(0)
        s, h, H = WINDOW_W / 40.0, WINDOW_H / 40.0, float(WINDOW_H)
        car = self.car
        v = car.hull.linearVelocity
        speed = math.sqrt(v[0] * v[0] + v[1] * v[1])
        shapes = [(speed, (5 * s, 6 * s, H - (h + h * 0.02 * speed), H - h), (255, 255, 255))]
        shapes += [(w.omega, ((7 + k) * s, (8 + k) * s, H - (h + h * 0.01 * w.omega), H - h),
                    (0, 0, 255) if k < 2 else (51, 0, 255)) for k, w in enumerate(car.wheels)]
        steer, gyro = car.wheels[0].joint.angle, car.hull.angularVelocity
        shapes += [(steer, (20 * s, (20 - 10.0 * steer) * s, H - 4 * h, H - 2 * h), (0, 255, 0)),
                   (gyro, (30 * s, (30 - 0.8 * gyro) * s, H - 4 * h, H - 2 * h), (255, 0, 0))]
        kx, ky = canvas.shape[1] / WINDOW_W, canvas.shape[0] / (WINDOW_H - _BAR_TOP)
        for value, (x0, x1, y0, y1), color in shapes:
            if abs(value) > 1e-4:  # the stock `render_if_min`
                c0, c1 = sorted((math.floor(x0), math.floor(x1)))
                r0, r1 = sorted((math.floor(y0), math.floor(y1)))
                # window pixels [c0, c1] x [r0, r1] -> canvas pixels whose centres they cover
                rows = slice(max(round((r0 - _BAR_TOP) * ky), 0), max(round((r1 + 1 - _BAR_TOP) * ky), 0))
                canvas[rows, max(round(c0 * kx), 0):max(round((c1 + 1) * kx), 0)] = color
        return np.maximum(halve(canvas, SUPERSAMPLE), self._text_bar(f"{self.reward:04.0f}"))

    def _text_bar(self, s: str) -> np.ndarray:
        """[12, 96, 3] uint8: the score text's area average on the black strip, once per value."""
        if self._text_pixels is None or self._text_pixels[0] != s:
            text = self._text_array(s).astype(np.float64)      # [th, tw, 3]
            th, tw = text.shape[:2]
            left, top = 60 - tw // 2, int(WINDOW_H - WINDOW_H * 2.5 / 40.0) - th // 2 - _BAR_TOP
            wx, wy = self._text_weights
            rows, cols = np.arange(top, top + th), np.arange(left, left + tw)
            seen_r, seen_c = (rows >= 0) & (rows < len(wy)), (cols >= 0) & (cols < len(wx))
            wyr, wxc, text = wy[rows[seen_r]], wx[cols[seen_c]], text[seen_r][:, seen_c]
            bar = np.stack([wyr.T @ text[..., c] @ wxc for c in range(3)], axis=-1)  # [12, 96, 3]
            self._text_pixels = (s, np.rint(bar).clip(0, 255).astype(np.uint8))
        return self._text_pixels[1]

    def _text_array(self, s: str) -> np.ndarray:
        """The stock score text as [h, w, 3] uint8 pixels."""
        pygame.font.init()
        surface = self._score_text(s)
        w, h = surface.get_size()
        return np.frombuffer(pygame.image.tobytes(surface, "RGB"), dtype=np.uint8).reshape(h, w, 3)


def _area_weights(n_in: int, n_out: int) -> np.ndarray:
    """[n_in, n_out]: how much of output pixel j source pixel i covers (rows sum to n_out / n_in), the
    weights of an area-averaging resize from n_in to n_out pixels."""
    edges = np.arange(n_in + 1) * (n_out / n_in)                    # source pixel edges, in output pixels
    lo, hi = edges[:-1, None], edges[1:, None]
    j = np.arange(n_out)[None, :]
    return np.clip(np.minimum(hi, j + 1) - np.maximum(lo, j), 0.0, None)
