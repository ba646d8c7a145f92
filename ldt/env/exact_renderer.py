"""A CarRacing-v3 whose frames are bit-identical to gymnasium's and that steps several times faster.

Physics, rewards, terminations, info, spaces and seeding are gymnasium's own code, inherited unchanged.
Only rendering is overridden, and every override writes the very same bytes:

- `_render_road` transforms all ~800 grass and road polygons at once with numpy (the same IEEE
  operations, in the same order, as pygame's `Vector2.rotate_rad` and the stock arithmetic), keeps
  what the stock culling keeps, and of that skips the polygons that provably change no pixel that
  reaches an image: those outside the window, and those only in the strip that the black indicator
  bar paints over. When the playfield square covers the window, it is one `fill` of the pixel value
  gfxdraw would write, instead of a scanline polygon fill.
- `_draw_car` (state frames; frames with skid marks use the stock `Car.draw`) does Box2D's float32
  `transform * vertex` in numpy float32 and the screen transform in one go.
- A 96x96 state frame skips the 1000x800 flip: smoothscale's horizontal pass commutes with a
  vertical flip, so the road is shrunk to 96 columns first and only that is flipped
  (`_state_pixels`). The font is loaded once, the score text rendered only when it changes, and
  surfaces are reused.

`rgb_array` and `human` frames go through the same code except the last point (stock flip and
`Car.draw` with skid marks). `tests/test_exact_renderer.py` steps this env and gymnasium's side by side
and asserts `np.array_equal` on every frame; verified against gymnasium 1.4.0 with pygame-ce 2.5.8.
"""

from __future__ import annotations

import math
import warnings

import gymnasium
import numpy as np
import pygame
from gymnasium.envs.box2d.car_dynamics import SIZE, WHEEL_R, WHEEL_W, WHEEL_WHITE
from gymnasium.envs.box2d.car_racing import (
    GRASS_DIM,
    MAX_SHAPE_DIM,
    PLAYFIELD,
    STATE_H,
    STATE_W,
    VIDEO_H,
    VIDEO_W,
    WINDOW_H,
    WINDOW_W,
    ZOOM,
    SCALE,
    CarRacing,
)
from pygame import gfxdraw

VERIFIED_GYMNASIUM = "1.4.0"

# pygame-ce's Vector2.rotate_rad special-cases angles within this of a multiple of pi/2
_VECTOR_EPSILON = 1e-6

# gfxdraw truncates float coordinates to ints and anti-aliased edges reach one pixel beyond the
# vertices' integer bounding box; a polygon whose float bounding box misses the visible area by
# more than this margin cannot change a visible pixel.
_MARGIN = 3.0

# `_render_indicators` paints rows [WINDOW_H - 5h, WINDOW_H) of the flipped surface black in every
# render mode, so rows [0, 5h) of the unflipped road surface never reach any image.
_HIDDEN_ROWS = 5 * WINDOW_H / 40.0

# Stock culling keeps a polygon when any vertex lies in the window grown by MAX_SHAPE_DIM.
_CULL_LO_X, _CULL_HI_X = -MAX_SHAPE_DIM, WINDOW_W + MAX_SHAPE_DIM
_CULL_LO_Y, _CULL_HI_Y = -MAX_SHAPE_DIM, WINDOW_H + MAX_SHAPE_DIM
_CULL_LO, _CULL_HI = np.array([_CULL_LO_X, _CULL_LO_Y]), np.array([_CULL_HI_X, _CULL_HI_Y])
# What can reach an image: the window's columns, and its rows below the hidden strip.
_SEEN_LO = np.array([-_MARGIN, _HIDDEN_ROWS - _MARGIN])
_SEEN_HI = np.array([WINDOW_W + _MARGIN, WINDOW_H + _MARGIN])


def _grass_polygons() -> np.ndarray:
    """The stock grass patches, in the stock order. [400, 4, 2] world coordinates."""
    polys = []
    for x in range(-20, 20, 2):
        for y in range(-20, 20, 2):
            polys.append([
                (GRASS_DIM * x + GRASS_DIM, GRASS_DIM * y + 0),
                (GRASS_DIM * x + 0, GRASS_DIM * y + 0),
                (GRASS_DIM * x + 0, GRASS_DIM * y + GRASS_DIM),
                (GRASS_DIM * x + GRASS_DIM, GRASS_DIM * y + GRASS_DIM),
            ])
    return np.array(polys, dtype=np.float64)


_GRASS = _grass_polygons()
_N_GRASS = len(_GRASS)
_FIELD = np.array([(PLAYFIELD, PLAYFIELD), (PLAYFIELD, -PLAYFIELD),
                   (-PLAYFIELD, -PLAYFIELD), (-PLAYFIELD, PLAYFIELD)], dtype=np.float64)


def to_screen(points: np.ndarray, zoom: float, translation, angle: float) -> np.ndarray:
    """[..., 2] world points -> screen points, bit-identical to the stock per-vertex Python.

    Stock: `Vector2(p).rotate_rad(angle)` then `(x * zoom + tx, y * zoom + ty)`. This reproduces
    pygame-ce's rotation helper: fmod into [0, 2pi), exact quarter turns near multiples of pi/2,
    else libm sin/cos (math.sin/math.cos call the same libm) and the same multiply/add order.
    """
    x, y = points[..., 0], points[..., 1]
    a = math.fmod(angle, 2 * math.pi)
    if a < 0:
        a += 2 * math.pi
    if math.fmod(a + _VECTOR_EPSILON, math.pi / 2) < 2 * _VECTOR_EPSILON:
        quarter = int((a + _VECTOR_EPSILON) / (math.pi / 2)) % 4
        rx, ry = ((x, y), (-y, x), (-x, -y), (y, -x))[quarter]
    else:
        s, c = math.sin(a), math.cos(a)
        rx = c * x - s * y
        ry = s * x + c * y
    out = np.empty(points.shape, dtype=np.float64)
    out[..., 0] = rx * zoom + translation[0]
    out[..., 1] = ry * zoom + translation[1]
    return out


def drawn_mask(screen: np.ndarray) -> np.ndarray:
    """[N, V, 2] screen polygons -> [N] bool: polygons the stock code draws AND that can change a
    pixel that reaches an image (a subset of what stock draws; the rest draw nothing visible)."""
    stock = ((screen >= _CULL_LO) & (screen <= _CULL_HI)).all(axis=2).any(axis=1)  # a vertex inside
    visible = (screen.max(axis=1) >= _SEEN_LO).all(axis=1) & (screen.min(axis=1) <= _SEEN_HI).all(axis=1)
    return stock & visible


def near_window(centres: np.ndarray, reach: np.ndarray, zoom: float, translation, angle: float) -> np.ndarray:
    """[N] bool, a cheap superset of `drawn_mask`: polygons whose centre lies close enough to the
    visible area that their bounding box might meet it. `reach` is sqrt(2) x each polygon's
    radius (its bounding box lies in that distance of its centre), in world units."""
    cx, cy = 0.5 * WINDOW_W, 0.5 * (_HIDDEN_ROWS + WINDOW_H)
    half_diag = math.hypot(0.5 * WINDOW_W + _MARGIN, 0.5 * (WINDOW_H - _HIDDEN_ROWS) + _MARGIN)
    c, s = math.cos(angle), math.sin(angle)
    dx, dy = (cx - translation[0]) / zoom, (cy - translation[1]) / zoom
    qx, qy = c * dx + s * dy, -s * dx + c * dy  # the visible area's centre in world coordinates
    limit = 1.01 * (half_diag / zoom + reach) + 1e-3  # generous: float error only widens it
    return np.square(centres[:, 0] - qx) + np.square(centres[:, 1] - qy) <= np.square(limit)


def field_covers_window(zoom: float, translation, angle: float, margin: float = _MARGIN) -> bool:
    """True when the playfield square contains the whole window grown by `margin` pixels, so that
    its scanline fill paints every pixel whichever way its edges round. The window's corners are
    taken back to world coordinates (the float error there is far below the margin)."""
    c, s = math.cos(angle), math.sin(angle)
    inner = PLAYFIELD - (margin + 1.0) / zoom
    for px, py in ((-margin, -margin), (WINDOW_W + margin, -margin),
                   (WINDOW_W + margin, WINDOW_H + margin), (-margin, WINDOW_H + margin)):
        dx, dy = (px - translation[0]) / zoom, (py - translation[1]) / zoom
        wx, wy = c * dx + s * dy, -s * dx + c * dy  # rotate by -angle
        if not (abs(wx) < inner and abs(wy) < inner):
            return False
    return True


class ExactCarRacing(CarRacing):
    """gymnasium's CarRacing with faster, pixel-identical rendering (see the module docstring)."""

    def __init__(self, *args, **kwargs):
        if gymnasium.__version__ != VERIFIED_GYMNASIUM:
            warnings.warn(
                f"ldt's ExactCarRacing was verified pixel-identical against gymnasium "
                f"{VERIFIED_GYMNASIUM}, found {gymnasium.__version__}: run tests/test_exact_renderer.py",
                RuntimeWarning, stacklevel=2)
        super().__init__(*args, **kwargs)
        self._font: pygame.font.Font | None = None
        self._text: tuple[str, pygame.Surface] | None = None
        # (the road_poly list it was built from, its length, what `_polygons` returns)
        self._road: tuple[list, int, tuple] | None = None
        self._surfaces: dict = {}  # reused surfaces by name, and the display they were made under
        self._car: tuple | None = None  # (the Car, its fixtures' local vertices, float32)
        self._bg_pixel: tuple[tuple, int] | None = None  # (bg colour, mapped pixel gfxdraw writes)

    # -- the stock `_render`, with a cached font and score text ---------------------------------
    def _render(self, mode: str):
        assert mode in self.metadata["render_modes"]

        pygame.font.init()
        if self.screen is None and mode == "human":
            pygame.display.init()
            self.screen = pygame.display.set_mode((WINDOW_W, WINDOW_H))
        if self.clock is None:
            self.clock = pygame.time.Clock()

        if "t" not in self.__dict__:
            return  # reset() not called yet

        self.surf = self._canvas()  # `_render_road` paints all of it, as on the stock fresh surface

        assert self.car is not None
        angle = -self.car.hull.angle
        zoom = 0.1 * SCALE * max(1 - self.t, 0) + ZOOM * SCALE * min(self.t, 1)
        scroll_x = -(self.car.hull.position[0]) * zoom
        scroll_y = -(self.car.hull.position[1]) * zoom
        trans = pygame.math.Vector2((scroll_x, scroll_y)).rotate_rad(angle)
        trans = (WINDOW_W / 2 + trans[0], WINDOW_H / 4 + trans[1])

        self._render_road(zoom, trans, angle)
        if mode in ["state_pixels_list", "state_pixels"]:
            self._draw_car(zoom, trans, angle)
        else:  # with skid marks: the stock code
            self.car.draw(self.surf, zoom, trans, angle, True)

        text = self._score_text(f"{self.reward:04.0f}")
        text_rect = text.get_rect()
        text_rect.center = (60, WINDOW_H - WINDOW_H * 2.5 / 40.0)
        if mode == "state_pixels" and self._overlay_fits(text_rect):
            return self._state_pixels(text, text_rect)

        self.surf = pygame.transform.flip(self.surf, False, True)

        self._render_indicators(WINDOW_W, WINDOW_H)

        self.surf.blit(text, text_rect)

        if mode == "human":
            pygame.event.pump()
            self.clock.tick(self.metadata["render_fps"])
            assert self.screen is not None
            self.screen.fill(0)
            self.screen.blit(self.surf, (0, 0))
            pygame.display.flip()
        elif mode == "rgb_array":
            return self._create_image_array(self.surf, (VIDEO_W, VIDEO_H))
        elif mode == "state_pixels":
            return self._create_image_array(self.surf, (STATE_W, STATE_H))
        else:
            return self.isopen

    def _canvas(self, name: str = "road", size: tuple[int, int] = (WINDOW_W, WINDOW_H)) -> pygame.Surface:
        """Reused surfaces instead of new ones every frame, in the pixel format a new window-size
        `pygame.Surface` would get (which depends on whether a display is open)."""
        display = pygame.display.get_surface()
        if self._surfaces.get("display", False) is not display:
            self._surfaces = {"display": display}
        if name not in self._surfaces:
            like = self._surfaces["road"] if name != "road" else None
            self._surfaces[name] = pygame.Surface(size) if like is None else pygame.Surface(size, 0, like)
        return self._surfaces[name]

    # -- state_pixels without the full-size flip ------------------------------------------------
    def _overlay_fits(self, text_rect: pygame.Rect) -> bool:
        """True when the indicator bars and the score stay inside the black bar's rows, as they
        nearly always do (a bar taller than the strip sends the frame down the stock path)."""
        car = self.car
        v = car.hull.linearVelocity
        true_speed = np.sqrt(np.square(v[0]) + np.square(v[1]))  # the stock indicator's speed
        tallest = max([0.02 * true_speed] + [0.01 * w.omega for w in car.wheels])  # in units of H/40
        return tallest < 3.5 and text_rect.top >= WINDOW_H - _HIDDEN_ROWS + _MARGIN

    def _state_pixels(self, text: pygame.Surface, text_rect: pygame.Rect) -> np.ndarray:
        """The stock flip + indicators + smoothscale to 96x96, with a tenth of the flipping.

        pygame's smoothscale shrinks each row horizontally, then the columns vertically. The row pass
        commutes with a vertical flip, so: shrink the seen rows of the unflipped road to 96 columns
        and flip those; shrink the indicator strip (drawn exactly as stock, on its own surface);
        stack the two and let smoothscale's vertical pass finish. Same bytes, verified by the tests.
        """
        hidden = int(_HIDDEN_ROWS)
        road = self.surf
        self.surf = strip = self._canvas("strip")  # the stock drawing, where the black bar covers
        self._render_indicators(WINDOW_W, WINDOW_H)
        strip.blit(text, text_rect)
        top = pygame.transform.smoothscale(road.subsurface((0, hidden, WINDOW_W, WINDOW_H - hidden)),
                                           (STATE_W, WINDOW_H - hidden))
        bottom = pygame.transform.smoothscale(strip.subsurface((0, WINDOW_H - hidden, WINDOW_W, hidden)),
                                              (STATE_W, hidden))
        column = self._canvas("column", (STATE_W, WINDOW_H))  # [W=96, H=800]: rows shrunk, flipped
        column.blit(pygame.transform.flip(top, False, True), (0, 0))
        column.blit(bottom, (0, WINDOW_H - hidden))
        return self._create_image_array(column, (STATE_W, STATE_H))

    def _score_text(self, s: str) -> pygame.Surface:
        """The stock `Font(default, 42).render(s, True, white, black)`, loaded and rendered once."""
        if self._text is None or self._text[0] != s:
            if self._font is None:
                self._font = pygame.font.Font(pygame.font.get_default_font(), 42)
            self._text = (s, self._font.render(s, True, (255, 255, 255), (0, 0, 0)))
        return self._text[1]

    def _create_image_array(self, screen, size):
        """The stock smoothscale, read back in one C call instead of a strided numpy copy."""
        scaled = pygame.transform.smoothscale(screen, size)
        rgb = bytearray(pygame.image.tobytes(scaled, "RGB"))  # rows of RGB: [H, W, 3], writeable
        return np.frombuffer(rgb, dtype=np.uint8).reshape(size[1], size[0], 3)

    # -- the stock `Car.draw(..., draw_particles=False)`, vectorised ------------------------------
    def _draw_car(self, zoom, translation, angle):
        """The car's polygons in the stock drawing order, with `pygame.draw.polygon` as stock."""
        screen, counts, colors = self._car_polygons(zoom, translation, angle)
        screen = screen.tolist()
        start = 0
        for n, color in zip(counts, colors):
            pygame.draw.polygon(self.surf, color=color, points=screen[start:start + n])
            start += n

    def _car_polygons(self, zoom, translation, angle) -> tuple[np.ndarray, list[int], list]:
        """([V, 2] screen vertices, vertices per polygon, colours), polygons in the stock drawing order.

        Box2D's `transform * vertex` is float32 `(c*x - s*y) + px`, `(s*x + c*y) + py`: done here in
        numpy float32 for all vertices at once (same rounding), then the road's screen transform."""
        car = self.car
        if self._car is None or self._car[0] is not car:
            shapes = [[np.array(f.shape.vertices, dtype=np.float32) for f in obj.fixtures]
                      for obj in car.drawlist]
            self._car = (car, shapes)
        local, transforms, counts, colors = [], [], [], []  # per polygon, in the stock drawing order
        for obj, shapes in zip(car.drawlist, self._car[1]):
            trans = obj.transform
            rot, pos = trans.q, trans.position
            tf = (rot.c, rot.s, pos[0], pos[1])  # float32 values
            color = [int(c * 255) for c in obj.color]
            for vertices in shapes:
                local.append(vertices)
                transforms.append(tf)
                counts.append(len(vertices))
                colors.append(color)
                if "phase" not in obj.__dict__:
                    continue
                # the wheel's white stripe, exactly as the stock code computes it
                a1 = obj.phase
                a2 = obj.phase + 1.2  # radians
                s1, s2, c1, c2 = math.sin(a1), math.sin(a2), math.cos(a1), math.cos(a2)
                if s1 > 0 and s2 > 0:
                    continue
                if s1 > 0:
                    c1 = np.sign(c1)
                if s2 > 0:
                    c2 = np.sign(c2)
                white = [(-WHEEL_W * SIZE, +WHEEL_R * c1 * SIZE), (+WHEEL_W * SIZE, +WHEEL_R * c1 * SIZE),
                         (+WHEEL_W * SIZE, +WHEEL_R * c2 * SIZE), (-WHEEL_W * SIZE, +WHEEL_R * c2 * SIZE)]
                local.append(np.array(white, dtype=np.float64).astype(np.float32))  # b2Vec2 is float32
                transforms.append(tf)
                counts.append(4)
                colors.append(WHEEL_WHITE)
        v = np.concatenate(local)  # [V, 2] float32
        tf = np.repeat(np.array(transforms, dtype=np.float32), counts, axis=0)  # [V, 4] c, s, px, py
        world = np.empty_like(v)
        world[:, 0] = (tf[:, 0] * v[:, 0] - tf[:, 1] * v[:, 1]) + tf[:, 2]
        world[:, 1] = (tf[:, 1] * v[:, 0] + tf[:, 0] * v[:, 1]) + tf[:, 3]
        return to_screen(world.astype(np.float64), zoom, translation, angle), counts, colors

    # -- the stock `_render_road`, vectorised -----------------------------------------------------
    def _render_road(self, zoom, translation, angle):
        """Draws the stock road onto `self.surf`, painting every pixel (stock draws onto a new,
        black surface; this one is reused)."""
        surf = self.surf

        # background: the playfield square, never culled
        if field_covers_window(zoom, translation, angle):
            surf.fill(self._bg_mapped(surf))
        else:
            surf.fill(0)
            pts = to_screen(_FIELD, zoom, translation, angle).tolist()
            gfxdraw.aapolygon(surf, pts, self.bg_color)
            gfxdraw.filled_polygon(surf, pts, self.bg_color)

        # the grass patches, then the road and its borders, in the stock order
        verts, centres, reach, colors = self._polygons()
        near = np.flatnonzero(near_window(centres, reach, zoom, translation, angle))
        screen = to_screen(verts[near], zoom, translation, angle)  # [n, 4, 2]
        keep = drawn_mask(screen)
        grass_color = self.grass_color
        for i, pts in zip(near[keep].tolist(), screen[keep].tolist()):
            if i < _N_GRASS:
                color = grass_color
            else:
                # tile colours are arrays the contact listener edits in place: read them every frame
                color = [int(c) for c in colors[i - _N_GRASS]]
            gfxdraw.aapolygon(surf, pts, color)
            gfxdraw.filled_polygon(surf, pts, color)

    def _polygons(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
        """Grass patches then `self.road_poly`: [400 + N, 4, 2] world vertices, [400 + N, 2]
        centres, [400 + N] reach (see `near_window`), and the road's colour objects; rebuilt when
        reset() makes a new track."""
        rp = self.road_poly
        if self._road is None or self._road[0] is not rp or self._road[1] != len(rp):
            road = np.array([[(p[0], p[1]) for p in poly] for poly, _ in rp], dtype=np.float64)
            verts = np.concatenate([_GRASS, road.reshape(len(rp), 4, 2)])
            centres = verts.mean(axis=1)
            reach = math.sqrt(2) * np.linalg.norm(verts - centres[:, None, :], axis=2).max(axis=1)
            self._road = (rp, len(rp), (verts, centres, reach, [c for _, c in rp]))
        return self._road[2]

    def _bg_mapped(self, surf: pygame.Surface) -> int:
        """The mapped pixel value gfxdraw writes for `self.bg_color` on `surf`, found by letting
        gfxdraw write it (its colour conversion is the reference, floats included)."""
        key = (tuple(np.asarray(self.bg_color).tolist()), surf.get_bitsize(), surf.get_masks())
        if self._bg_pixel is None or self._bg_pixel[0] != key:
            probe = pygame.Surface((1, 1), 0, surf)
            gfxdraw.pixel(probe, 0, 0, self.bg_color)
            self._bg_pixel = (key, probe.get_at_mapped((0, 0)))
        return self._bg_pixel[1]
