"""ldt/CarRacing-v3 is gymnasium's CarRacing-v3: same frames (np.array_equal), rewards, ends and info."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pygame
import pytest

import ldt.env.factory  # noqa: F401  (registers ldt/CarRacing-v3)
from ldt.env import exact_renderer as fc
from ldt.env.factory import make_env

from drives import actions as drive_actions  # noqa: E402  (tests/ is on the path)


def test_gymnasium_is_the_verified_version():
    # a gymnasium upgrade must come with a fresh run of this file and a new VERIFIED_GYMNASIUM
    assert gymnasium.__version__ == fc.VERIFIED_GYMNASIUM == "1.4.0"


def test_other_gymnasium_version_warns(monkeypatch):
    monkeypatch.setattr(gymnasium, "__version__", "9.9.9")
    with pytest.warns(RuntimeWarning, match="verified pixel-identical against gymnasium 1.4.0"):
        fc.ExactCarRacing()
    monkeypatch.undo()
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        fc.ExactCarRacing()


def test_registered_on_import_with_stock_spec():
    fast, stock = gymnasium.spec("ldt/CarRacing-v3"), gymnasium.spec("CarRacing-v3")
    assert fast.entry_point == "ldt.env.exact_renderer:ExactCarRacing"
    assert (fast.max_episode_steps, fast.reward_threshold) == (stock.max_episode_steps, stock.reward_threshold)
    env = make_env("exact")
    assert isinstance(env.unwrapped, fc.ExactCarRacing)
    assert env.observation_space == make_env("stock").observation_space
    assert env.action_space == make_env("stock").action_space


# ---- the driver: tests/drives.py ----

def _episode_pair(seed: int, max_steps: int = 1000, **kwargs):
    """Steps stock and fast side by side; yields (step, stock result, fast result, stock, fast)."""
    stock, fast = make_env("stock", **kwargs), make_env("exact", **kwargs)
    obs_s, info_s = stock.reset(seed=seed)
    obs_f, info_f = fast.reset(seed=seed)
    yield 0, (obs_s, 0.0, False, False, info_s), (obs_f, 0.0, False, False, info_f), stock, fast
    actions = drive_actions(seed)
    for step in range(1, max_steps + 1):
        action = np.asarray(next(actions)(stock.unwrapped), dtype=np.float32)
        rs, rf = stock.step(action), fast.step(action)
        yield step, rs, rf, stock, fast
        if rs[2] or rs[3]:
            break
    stock.close()
    fast.close()


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_full_episode_is_bit_identical(seed):
    last, ended, off_road = 0, None, 0
    for step, (obs_s, r_s, term_s, trunc_s, info_s), (obs_f, r_f, term_f, trunc_f, info_f), stock, _ in \
            _episode_pair(seed):
        assert obs_s.dtype == obs_f.dtype == np.uint8 and obs_s.shape == obs_f.shape == (96, 96, 3)
        assert np.array_equal(obs_s, obs_f), f"seed {seed}: frame {step} differs"
        assert (r_s, term_s, trunc_s) == (r_f, term_f, trunc_f), f"seed {seed}: step {step}"
        assert info_s == info_f, f"seed {seed}: info at step {step}"
        last, ended = step, (term_s, trunc_s, info_s)
        u = stock.unwrapped
        off_road += all(not w.tiles for w in u.car.wheels)
        visited, tiles = u.tile_visited_count, len(u.track)
    # each seed covers what it was meant to: a full episode on and off the road, or leaving the playfield
    if seed == 2:
        assert ended[0] and ended[2] == {"lap_finished": False} and last < 1000
        assert off_road > 20, "the car should spend some frames off the road"
    elif seed == 3:
        assert ended[0] and ended[2] == {"lap_finished": True} and last < 1000
    else:
        assert off_road > 20, "the car should spend some frames off the road"
        assert last == 1000 and ended[1], f"seed {seed} ended early at {last}: {ended}"
        assert visited > 0.2 * tiles, f"the driving segments should visit a good share of the tiles: {visited}"


@pytest.mark.slow
def test_rgb_array_and_domain_randomize_are_identical():
    """`render()` in rgb_array mode (600x400, skid marks drawn) and randomised (float) colours."""
    for kwargs in ({"render_mode": "rgb_array"}, {"domain_randomize": True}):
        for step, rs, rf, stock, fast in _episode_pair(1, max_steps=150, **kwargs):
            assert np.array_equal(rs[0], rf[0]), f"{kwargs}: frame {step}"
            assert rs[1:] == rf[1:]
            if kwargs.get("render_mode") == "rgb_array" and step % 10 == 0:
                a, b = stock.render(), fast.render()
                assert a.shape == b.shape == (400, 600, 3) and np.array_equal(a, b), f"render {step}"


def test_tall_indicator_bars_take_the_stock_path(monkeypatch):
    """A wheel spinning fast enough draws its bar above the black strip: still the stock frame."""
    fallbacks = []
    fits = fc.ExactCarRacing._overlay_fits
    monkeypatch.setattr(fc.ExactCarRacing, "_overlay_fits",
                        lambda self, rect: fallbacks.append(not fits(self, rect)) or not fallbacks[-1])
    stock, fast = make_env("stock"), make_env("exact")
    assert np.array_equal(stock.reset(seed=6)[0], fast.reset(seed=6)[0])
    for step in range(80):
        for env in (stock, fast):  # the same push on both: a wheel's omega drives its bar's height
            env.unwrapped.car.wheels[step % 4].omega = 80.0 * (step % 9)
        action = np.array([0.3 * math.sin(step / 7), 0.4, 0.0], dtype=np.float32)
        rs, rf = stock.step(action), fast.step(action)
        assert np.array_equal(rs[0], rf[0]), f"frame {step}"
        assert rs[1:] == rf[1:]
    assert any(fallbacks) and not all(fallbacks)


def test_human_mode_runs_and_stays_identical():
    """`human` mode opens a window (SDL's dummy driver here); run apart so that no display stays open."""
    code = (
        "import numpy as np, ldt\n"
        "from ldt.env.factory import make_env\n"
        "s, f = make_env('stock', render_mode='human'), make_env('exact', render_mode='human')\n"
        "a, b = s.reset(seed=4)[0], f.reset(seed=4)[0]\n"
        "assert np.array_equal(a, b)\n"
        "for t in range(30):\n"
        "    act = np.array([np.sin(t / 5), 0.5, 0.0], np.float32)\n"
        "    a, b = s.step(act)[0], f.step(act)[0]\n"
        "    assert np.array_equal(a, b), t\n"
        "f.close(); s.close(); print('ok')\n"
    )
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-2000:]


# ---- the pieces the speed comes from ------------------------------------------------------------

def test_to_screen_matches_vector2_rotation_bit_for_bit():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-400, 400, size=(64, 2))
    quarter = [k * math.pi / 2 + d for k in range(-5, 6) for d in (0.0, 3e-7, -3e-7, 2e-6)]
    for angle in list(rng.uniform(-20, 20, size=200)) + quarter:
        zoom, trans = float(rng.uniform(0.5, 20)), tuple(rng.uniform(-3000, 3000, size=2).tolist())
        got = fc.to_screen(pts, zoom, trans, angle)
        for p, g in zip(pts, got):
            v = pygame.math.Vector2(tuple(p)).rotate_rad(angle)
            assert (v[0] * zoom + trans[0], v[1] * zoom + trans[1]) == tuple(g), angle


def test_culling_only_drops_polygons_that_draw_no_visible_pixel():
    """Every polygon the stock code draws and the fast path skips leaves the visible rows unchanged;
    `near_window` never drops a polygon that `drawn_mask` keeps."""
    env = fc.ExactCarRacing()
    env.reset(seed=5)
    verts, centres, reach, _ = env._polygons()
    rng = np.random.default_rng(1)
    visible_rows = slice(int(fc._HIDDEN_ROWS), fc.WINDOW_H)
    checked = 0
    for _ in range(40):
        angle = float(rng.uniform(-7, 7))
        zoom = float(rng.choice([0.7, 5.0, fc.ZOOM * fc.SCALE]))
        trans = tuple(rng.uniform(-6000, 6000, size=2).tolist())
        screen = fc.to_screen(verts, zoom, trans, angle)
        x, y = screen[..., 0], screen[..., 1]
        stock = ((x >= fc._CULL_LO_X) & (x <= fc._CULL_HI_X) & (y >= fc._CULL_LO_Y)
                 & (y <= fc._CULL_HI_Y)).any(axis=1)
        keep = fc.drawn_mask(screen)
        assert not (keep & ~stock).any()
        assert not (keep & ~fc.near_window(centres, reach, zoom, trans, angle)).any()
        for i in np.flatnonzero(stock & ~keep)[:25]:
            surf = pygame.Surface((fc.WINDOW_W, fc.WINDOW_H))
            surf.fill((10, 20, 30))
            before = pygame.surfarray.array3d(surf)
            pts = screen[i].tolist()
            pygame.gfxdraw.aapolygon(surf, pts, (255, 255, 255))
            pygame.gfxdraw.filled_polygon(surf, pts, (255, 255, 255))
            after = pygame.surfarray.array3d(surf)
            assert np.array_equal(before[:, visible_rows], after[:, visible_rows]), (i, pts)
            checked += 1
    assert checked > 100


def test_background_fill_equals_the_stock_polygon():
    """When the playfield covers the window, one fill paints what gfxdraw's polygon would."""
    env = fc.ExactCarRacing(domain_randomize=True)
    rng = np.random.default_rng(2)
    covered = 0
    for k in range(30):
        env.reset(seed=k)
        angle, zoom = float(rng.uniform(-7, 7)), fc.ZOOM * fc.SCALE
        pos = rng.uniform(-fc.PLAYFIELD, fc.PLAYFIELD, size=2)
        trans = pygame.math.Vector2((-pos[0] * zoom, -pos[1] * zoom)).rotate_rad(angle)
        trans = (fc.WINDOW_W / 2 + trans[0], fc.WINDOW_H / 4 + trans[1])
        if not fc.field_covers_window(zoom, trans, angle):
            continue
        covered += 1
        ref = pygame.Surface((fc.WINDOW_W, fc.WINDOW_H))
        pts = fc.to_screen(fc._FIELD, zoom, trans, angle).tolist()
        pygame.gfxdraw.aapolygon(ref, pts, env.bg_color)
        pygame.gfxdraw.filled_polygon(ref, pts, env.bg_color)
        fast = pygame.Surface((fc.WINDOW_W, fc.WINDOW_H))
        fast.fill(env._bg_mapped(fast))
        assert np.array_equal(pygame.surfarray.pixels2d(ref), pygame.surfarray.pixels2d(fast)), k
    assert covered >= 5
