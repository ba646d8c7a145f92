"""The `fast` renderer (ldt/CarRacingLowRes-v3): CarRacing-v3's physics, rewards and ends, frames close to stock."""

from __future__ import annotations

import json
import subprocess
import sys

import gymnasium
import numpy as np
import pytest
from clirun import ldt as run_ldt

import ldt.env.factory  # noqa: F401  (registers the envs)
from ldt.env import lowres_renderer as lr
from ldt.core.errors import ContractError
from ldt.env.factory import ObsTransform, Renderer, make_env, renderer_of_meta

from drives import labelled_actions  # noqa: E402  (tests/ is on the path)


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean(np.square(a.astype(np.float64) - b.astype(np.float64))))
    return float("inf") if mse == 0 else 10 * np.log10(255.0 ** 2 / mse)


def car_state(u) -> tuple:
    hull = u.car.hull
    return (tuple(hull.position), hull.angle, tuple(hull.linearVelocity), hull.angularVelocity,
            tuple(w.omega for w in u.car.wheels), u.tile_visited_count, u.reward)


def _drive(seed: int):
    """Steps the exact and the fast env side by side on a recorded drive; yields per step
    (regime, exact result, fast result, exact env)."""
    exact, fast = make_env(renderer="exact"), make_env(renderer="fast")
    obs_e, info_e = exact.reset(seed=seed)
    obs_f, info_f = fast.reset(seed=seed)
    assert info_e == info_f
    yield "zoom-in", (obs_e, 0.0, False, False, info_e), (obs_f, 0.0, False, False, info_f), exact, fast
    for step, (kind, act) in enumerate(labelled_actions(seed), start=1):
        u = exact.unwrapped
        action = np.asarray(act(u), dtype=np.float32)
        re, rf = exact.step(action), fast.step(action)
        off_road = all(not w.tiles for w in u.car.wheels)
        regime = "zoom-in" if step < 50 else ("off-road" if off_road else "on-road")
        yield regime, re, rf, exact, fast
        if re[2] or re[3]:
            break
    exact.close()
    fast.close()


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 2, 3])  # a mixed full episode; leaving the playfield; a finished lap
def test_same_physics_rewards_and_ends_as_carracing_frames_within_bounds(seed):
    to_model = ObsTransform()  # the paper's 64x64 grayscale: what the VAE sees
    model_psnr: dict[str, list[float]] = {}
    ended, steps = None, 0
    for regime, (obs_e, r_e, term_e, trunc_e, info_e), (obs_f, r_f, term_f, trunc_f, info_f), e, f in _drive(seed):
        assert (r_e, term_e, trunc_e) == (r_f, term_f, trunc_f), f"seed {seed}: step {steps}"
        assert info_e == info_f
        assert car_state(e.unwrapped) == car_state(f.unwrapped), f"seed {seed}: state at step {steps}"
        assert obs_f.dtype == np.uint8 and obs_f.shape == obs_e.shape == (96, 96, 3)
        p = psnr(to_model(obs_e), to_model(obs_f))
        assert p > 28.0, f"seed {seed}: frame {steps} at {p:.1f} dB"  # no frame is badly off
        model_psnr.setdefault(regime, []).append(p)
        ended, steps = (term_e, trunc_e, info_e), steps + 1
    if seed == 2:
        assert ended[0] and ended[2] == {"lap_finished": False}  # left the playfield: -100, terminated
    elif seed == 3:
        assert ended[0] and ended[2] == {"lap_finished": True}
    else:
        assert ended[1] and steps == 1001
    # the bound: >= 35 dB mean at the model's input in every regime the drive went through
    for regime, values in model_psnr.items():
        assert np.mean(values) >= 35.0, f"seed {seed}, {regime}: {np.mean(values):.1f} dB"
    assert "zoom-in" in model_psnr and "on-road" in model_psnr


def test_frames_differ_from_exact_but_stay_close():
    """Not the exact env under another name: the pixels differ, by a few dB-worth of edge pixels."""
    exact, fast = make_env(renderer="exact"), make_env(renderer="fast")
    a, b = exact.reset(seed=5)[0], fast.reset(seed=5)[0]
    differ, psnrs = [], []
    for t in range(120):
        action = np.array([0.2 * np.sin(t / 9), 0.4, 0.0], dtype=np.float32)
        a, b = exact.step(action)[0], fast.step(action)[0]
        differ.append(not np.array_equal(a, b))
        psnrs.append(psnr(a, b))
    assert all(differ)             # another drawing, not the exact env under another name
    assert np.mean(psnrs) > 38.0   # 96x96 RGB (measured ~45 dB)
    # the indicator bar (speed, ABS, steering, gyro) is the telemetry a model reads: drawn faithfully
    bar = slice(lr.ROAD_ROWS, 96)
    assert psnr(a[bar], b[bar]) > 30.0 and b[bar].max() > 0


def test_registered_with_the_stock_spec_and_renderer_names():
    spec, stock = gymnasium.spec("ldt/CarRacingLowRes-v3"), gymnasium.spec("CarRacing-v3")
    assert spec.entry_point == "ldt.env.lowres_renderer:LowResCarRacing"
    assert (spec.max_episode_steps, spec.reward_threshold) == (stock.max_episode_steps, stock.reward_threshold)
    env = make_env(renderer="fast")
    assert isinstance(env.unwrapped, lr.LowResCarRacing)
    assert env.observation_space == make_env("stock").observation_space
    assert Renderer.parse("fast") is Renderer.FAST and Renderer.FAST.env_id == "ldt/CarRacingLowRes-v3"
    assert Renderer.EXACT.env_id == "ldt/CarRacing-v3" and Renderer.STOCK.env_id == "CarRacing-v3"
    with pytest.raises(ContractError, match="unknown renderer 'lowres'"):
        Renderer.parse("lowres")
    # datasets written before renderers had names: their fast_env flag (true meant exact, not fast)
    assert renderer_of_meta({"fast_env": False}) == "stock" and renderer_of_meta({}) == "exact"
    assert renderer_of_meta({"fast_env": True}) is Renderer.EXACT
    assert renderer_of_meta({"renderer": "fast", "fast_env": True}) == "fast"
    with pytest.raises(ContractError, match="meta/ldt.json field 'renderer': unknown renderer 'turbo'"):
        renderer_of_meta({"renderer": "turbo"})


def test_videos_stay_pixel_identical():
    """Only observations are drawn at low resolution: rgb_array frames (videos) are the exact env's."""
    exact = make_env(renderer="exact", render_mode="rgb_array")
    fast = make_env(renderer="fast", render_mode="rgb_array")
    exact.reset(seed=1)
    fast.reset(seed=1)
    for t in range(20):
        action = np.array([0.3, 0.5, 0.0], dtype=np.float32)
        exact.step(action)
        fast.step(action)
    assert np.array_equal(exact.render(), fast.render())


def _files(root) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.slow
def test_renderer_is_recorded_and_a_resume_refuses_another(tmp_path):
    out = tmp_path / "raw"
    run_ldt("collect", "--behaviour", "pursuit:skill=0.9", "--episodes", "1", "--max-steps", "30", "--renderer", "fast",
         "--out", str(out))
    meta = json.loads((out / "meta" / "ldt.json").read_text())
    assert meta["renderer"] == "fast" and "fast_env" not in meta  # nothing new writes the older flag
    before = _files(out)
    for flags in ([], ["--renderer", "exact"], ["--stock-env"]):  # the default is exact: refused too
        res = run_ldt("collect", "--behaviour", "pursuit:skill=0.9", "--episodes", "2", "--max-steps", "30", "--resume",
                   *flags, "--out", str(out), check=False)
        assert res.returncode == 2, res.stderr[-2000:]
        assert "differs from the dataset's renderer fast; resume with --renderer fast" in res.stderr
        assert len(res.stderr.strip().splitlines()) == 1
        assert _files(out) == before  # nothing touched
    res = run_ldt("collect", "--behaviour", "pursuit:skill=0.9", "--episodes", "1", "--renderer", "fast", "--stock-env",
               "--out", str(tmp_path / "other"), check=False)
    assert res.returncode == 2 and "--stock-env contradicts --renderer fast" in res.stderr

    ev = tmp_path / "eval.json"
    run_ldt("eval", "--policy", "pursuit:skill=0.9", "--episodes", "1", "--max-steps", "30", "--renderer", "fast",
         "--out", str(ev))
    res = json.loads(ev.read_text())
    assert res["renderer"] == "fast" and res["env_id"] == "ldt/CarRacingLowRes-v3"


def test_lerobot_plugin_selects_the_renderer():
    """`--env.type=ldt_carracing --env.renderer=fast`: LeRobot's envs drawn by the fast renderer."""
    from lerobot_env_ldt.config import CarRacingEnv

    envs = CarRacingEnv(renderer="fast").create_envs(1)["ldt_carracing"][0]
    assert isinstance(envs.envs[0].unwrapped, lr.LowResCarRacing)
    obs, _ = envs.reset(seed=0)
    assert obs["pixels"].shape == (1, 96, 96, 3)
    assert not isinstance(CarRacingEnv().create_envs(1)["ldt_carracing"][0].envs[0].unwrapped, lr.LowResCarRacing)
    with pytest.raises(ValueError, match="--env.renderer 'lowres': choose one of exact, fast, stock"):
        CarRacingEnv(renderer="lowres")


@pytest.mark.slow
def test_fidelity_script_reports_psnr_per_regime_and_paired_returns(tmp_path):
    """scripts/renderer_fidelity.py (the numbers of docs/renderer.md), on short drives and two episodes."""
    from pathlib import Path

    out = tmp_path / "fidelity.json"
    script = Path(__file__).parent.parent / "scripts" / "renderer_fidelity.py"
    res = subprocess.run([sys.executable, str(script), "--seeds", "0", "--steps", "60", "--policy", "pursuit:skill=0.9",
                          "--episodes", "2", "--best-return", "500", "--out", str(out)],
                         capture_output=True, text=True, timeout=600,
                         env={**__import__("os").environ, "HF_HUB_OFFLINE": "1", "TQDM_DISABLE": "1"})
    assert res.returncode == 0, res.stderr[-3000:]
    data = json.loads(out.read_text())
    assert set(data["frames"]) == {"zoom-in", "on-road", "grass", "off-playfield"}
    for regime, row in data["frames"].items():
        assert row["frames"] > 0 and 35.0 < row["psnr_model_mean"] < 99.0, regime  # close, not identical
    paired = data["returns"]["pursuit:skill=0.9"]
    assert paired["episodes"] == 2 and paired["diff_mean"] == 0.0  # a state-based driver: the same episodes
    assert paired["exact_mean"] == paired["fast_mean"] and paired["diff_fraction_of_best"] == 0.0
