"""Steps/s of gymnasium's CarRacing-v3 vs ldt's two renderers (exact: pixel-identical; fast: drawn at 4x96), one core.

    python scripts/bench_env.py                 # stock vs exact vs fast, median of rotating repeats
    python scripts/bench_env.py --profile       # + where the exact env's time goes (cProfile)
    python scripts/bench_env.py --drivers       # + closed-loop drivers: on-road, grass, leaving the playfield

Every env replays the same recorded actions (a centre-line follower with noise: on-road driving,
the regime collection and training run in); physics are identical, so all drive the same episode. Each
repeat times every seed's full episode, reset included; the order of the envs rotates per repeat.
The stock env's rate depends strongly on what the camera sees, so `--drivers` also times both envs
under closed-loop drivers (actions computed from the car's state at every step, not replayed) that
keep the car on the road, on the grass beside it, or drive it off the playfield, and reports the
ratio's spread per regime. `ldt collect`'s end-to-end rate: scripts/bench_collect.py.
"""

from __future__ import annotations

import os

# one core, one thread: set before numpy (and its BLAS) is imported
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import cProfile  # noqa: E402
import math  # noqa: E402
import pstats  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import ldt  # noqa: E402, F401  (registers ldt/CarRacing-v3)
from ldt.env.factory import Renderer, make_env  # noqa: E402

NAMES = [r.value for r in Renderer]  # exact, fast, stock


ALL_CORES = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None


def pin_to_one_core() -> str:
    """Run on the first core this process may use; returns a description for the report."""
    if ALL_CORES is not None:
        os.sched_setaffinity(0, {ALL_CORES[0]})
        return f"pinned to core {ALL_CORES[0]}"
    return "not pinned (no sched_setaffinity here); BLAS limited to 1 thread"


def record_actions(seed: int, steps: int) -> list[np.ndarray]:
    """A noisy centre-line follower's actions for one episode (replayed open loop by both envs)."""
    env = make_env("exact")
    env.reset(seed=seed)
    u, rng, actions = env.unwrapped, np.random.default_rng(seed), []
    track = np.asarray([t[2:4] for t in u.track])
    for _ in range(steps):
        x, y = u.car.hull.position
        i = int(np.argmin(np.square(track[:, 0] - x) + np.square(track[:, 1] - y)))
        tx, ty = track[(i + 6) % len(track)]
        err = (math.atan2(ty - y, tx - x) - u.car.hull.angle - math.pi / 2 + math.pi) % (2 * math.pi) - math.pi
        speed = math.hypot(*u.car.hull.linearVelocity)
        a = np.array([np.clip(-2.0 * err + rng.normal(0, 0.2), -1, 1), 0.5 if speed < 50 else 0.0, 0.0],
                     dtype=np.float32)
        actions.append(a)
        if any(env.step(a)[2:4]):
            break
    env.close()
    return actions


def run_episodes(renderer: str, episodes: list[tuple[int, list[np.ndarray]]]) -> tuple[int, float, float]:
    """(steps, wall seconds, CPU seconds of this process) for resetting and replaying every episode."""
    env = make_env(renderer=renderer)
    steps, wall, cpu = 0, time.perf_counter(), time.process_time()
    for seed, actions in episodes:
        env.reset(seed=seed)
        for a in actions:
            steps += 1
            if any(env.step(a)[2:4]):
                break
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    env.close()
    return steps, wall, cpu


def bench_step_rate(episodes, repeats: int) -> dict[str, dict[str, float]]:
    """Median steps/s per env, by wall clock and by this process's CPU time (the steadier of the
    two on a shared machine: other processes on the core stretch wall time, not CPU time)."""
    rates = {clock: {n: [] for n in NAMES} for clock in ("wall", "cpu")}
    for r in range(repeats):
        for name in NAMES[r % 3:] + NAMES[:r % 3]:
            steps, wall, cpu = run_episodes(name, episodes)
            rates["wall"][name].append(steps / wall)
            rates["cpu"][name].append(steps / cpu)
        w, c = rates["wall"], rates["cpu"]
        print(f"  repeat {r + 1}/{repeats}: " + "   ".join(
            f"{n} {w[n][-1]:6.1f} steps/s ({c[n][-1]:6.1f} per CPU s, {c[n][-1] / c['stock'][-1]:.2f}x)"
            for n in NAMES))
    result = {}
    for clock, by_env in rates.items():
        result[clock] = {n: statistics.median(by_env[n]) for n in NAMES}
        for n in NAMES[1:]:
            pairs = [x / s for s, x in zip(by_env["stock"], by_env[n])]
            result[clock][f"{n}_ratio"] = statistics.median(pairs)
            result[clock][f"{n}_spread"] = (min(pairs), max(pairs))
    return result


def profile_fast(episodes, top: int) -> None:
    """Where a fast step's time goes: this thread's CPU time inside each stage (wrappers cost ~1 us
    a call), then the cProfile top functions."""
    import pygame
    from gymnasium.envs.box2d.car_dynamics import Car

    from ldt.env import exact_renderer as fc

    env = make_env("exact")
    spent: dict[str, float] = {}
    patched: list[tuple[object, str, object]] = []

    def timed(obj, attr: str, stage: str) -> None:
        inner = getattr(obj, attr)

        def wrapper(*a, **k):
            t = time.thread_time()
            try:
                return inner(*a, **k)
            finally:
                spent[stage] = spent.get(stage, 0.0) + time.thread_time() - t
        setattr(obj, attr, wrapper)  # raises for C types that refuse it
        patched.append((obj, attr, inner))

    stages = [
        (Car, "step", "physics: car.step (Python)"),
        (fc.ExactCarRacing, "_render", "render: all"),
        (fc.ExactCarRacing, "_render_road", "render: road (numpy culling + draw loop)"),
        (fc.gfxdraw, "filled_polygon", "render: road gfxdraw.filled_polygon"),
        (fc.gfxdraw, "aapolygon", "render: road gfxdraw.aapolygon"),
        (fc.ExactCarRacing, "_draw_car", "render: car"),
        (fc.ExactCarRacing, "_render_indicators", "render: indicators (stock code)"),
        (pygame.transform, "smoothscale", "render: smoothscale passes"),
        (pygame.transform, "flip", "render: flip (96 wide)"),
    ]
    steps, total = 0, 0.0
    for seed, actions in episodes:
        env.reset(seed=seed)
        world = env.unwrapped.world
        for obj, attr, stage in stages + [(world, "Step", "physics: Box2D world.Step (C)")]:
            try:
                timed(obj, attr, stage)
            except (AttributeError, TypeError):  # a C type that refuses the wrapper
                pass
        t = time.thread_time()
        for a in actions:
            steps += 1
            if any(env.step(a)[2:4]):
                break
        total += time.thread_time() - t
        for obj, attr, inner in reversed(patched):
            setattr(obj, attr, inner)
        patched.clear()
    nested = {"render: all": ["render: road (numpy culling + draw loop)", "render: car",
                              "render: indicators (stock code)", "render: smoothscale passes",
                              "render: flip (96 wide)"],
              "render: road (numpy culling + draw loop)": ["render: road gfxdraw.filled_polygon",
                                                           "render: road gfxdraw.aapolygon"]}
    own = dict(spent)
    for outer, inners in nested.items():
        own[outer] = spent.get(outer, 0.0) - sum(spent.get(i, 0.0) for i in inners)
    own["render: all"], own["render: other (_render glue, text, read-back)"] = 0.0, own["render: all"]
    own["step: other (gymnasium wrappers, rewards)"] = total - sum(own.values())
    print(f"\nwhere a fast step's CPU time goes ({steps} steps, {1e3 * total / steps:.2f} ms a step):")
    for stage, t in sorted(own.items(), key=lambda kv: -kv[1]):
        if t > 0:
            print(f"  {100 * t / total:5.1f}%  {1e3 * t / steps:6.3f} ms  {stage}")
    env.close()
    profile_renderer("exact", episodes, top)


def profile_renderer(renderer: str, episodes, top: int) -> None:
    """cProfile's top functions over replaying every episode with one renderer."""
    env = make_env(renderer=renderer)
    prof = cProfile.Profile()
    prof.enable()
    for seed, actions in episodes:
        env.reset(seed=seed)
        for a in actions:
            if any(env.step(a)[2:4]):
                break
    prof.disable()
    env.close()
    print(f"\ncProfile of the {renderer} renderer:")
    pstats.Stats(prof).sort_stats("tottime").print_stats(top)


# ---------------------------------------------------------------- closed-loop drivers, one per regime


def _track_and_car(env):
    u = env.unwrapped
    track = np.asarray([t[2:4] for t in u.track], dtype=np.float64)
    return track, u.car.hull


def _steer_towards(hull, tx: float, ty: float) -> float:
    local = hull.GetLocalPoint((float(tx), float(ty)))  # (x right, y forward)
    return float(np.clip(1.8 * math.atan2(local[0], local[1]), -1.0, 1.0))


def drive_on_road(env) -> np.ndarray:
    """pure pursuit of the centre line a few points ahead, at a moderate speed"""
    track, hull = _track_and_car(env)
    x, y = hull.position
    i = int(np.argmin(np.sum((track - (x, y)) ** 2, axis=1)))
    speed = math.hypot(*hull.linearVelocity)
    steer = _steer_towards(hull, *track[(i + 5) % len(track)])
    return np.array([steer, 0.4 if speed < 45 else 0.0, 0.0], np.float32)


def drive_on_grass(env) -> np.ndarray:
    """follows the track 25 units to its side (the road is ~13 wide): the camera sees mostly grass"""
    track, hull = _track_and_car(env)
    x, y = hull.position
    i = int(np.argmin(np.sum((track - (x, y)) ** 2, axis=1)))
    a, b = track[(i + 4) % len(track)], track[(i + 5) % len(track)]
    d = (b - a) / max(np.linalg.norm(b - a), 1e-9)
    target = b + 25.0 * np.array([-d[1], d[0]])  # to the left of the direction of travel
    speed = math.hypot(*hull.linearVelocity)
    return np.array([_steer_towards(hull, *target), 0.3 if speed < 30 else 0.0, 0.0], np.float32)


def drive_off_playfield(env) -> np.ndarray:
    """full throttle radially away from the map's centre until the car leaves the playfield (-100, done)"""
    _, hull = _track_and_car(env)
    x, y = hull.position
    r = max(math.hypot(x, y), 1e-6)
    steer = _steer_towards(hull, x + 50 * x / r, y + 50 * y / r)
    # throttle only once pointing outwards: full gas at full lock spins the rear-drive car in place
    return np.array([steer, 1.0 if abs(steer) < 0.3 else 0.1, 0.0], np.float32)


DRIVERS = {"on-road": drive_on_road, "grass": drive_on_grass, "off-playfield": drive_off_playfield}


def run_driver(renderer: str, driver, seeds: list[int], steps: int) -> tuple[int, float]:
    """(steps, CPU seconds of this thread inside env.reset/env.step only): the driver's own time is not the
    env's, and CPU time, unlike wall time, is not stretched by other processes on a shared core"""
    env = make_env(renderer=renderer, max_episode_steps=steps)
    n, spent = 0, 0.0
    for seed in seeds:
        t = time.thread_time()
        env.reset(seed=seed)
        spent += time.thread_time() - t
        done = False
        while not done:
            a = driver(env)
            t = time.thread_time()
            _, _, terminated, truncated, _ = env.step(a)
            spent += time.thread_time() - t
            n += 1
            done = terminated or truncated
    env.close()
    return n, spent


def bench_drivers(seeds: list[int], steps: int, repeats: int) -> None:
    print(f"\nclosed-loop drivers (seeds {seeds}, <= {steps} steps each; env CPU time only; {repeats} repeats):")
    for name, driver in DRIVERS.items():
        rates = {n: [] for n in NAMES}
        for r in range(repeats):
            for renderer in NAMES[r % 3:] + NAMES[:r % 3]:
                n, spent = run_driver(renderer, driver, seeds, steps)
                rates[renderer].append(n / spent)
        line = f"  {name:>13}: {n} steps; stock {statistics.median(rates['stock']):6.1f} steps per CPU s"
        for renderer in NAMES[1:]:
            ratios = [x / y for x, y in zip(rates[renderer], rates["stock"])]
            line += (f"; {renderer} {statistics.median(rates[renderer]):6.1f}, {statistics.median(ratios):.2f}x "
                     f"(min {min(ratios):.2f}, max {max(ratios):.2f})")
        print(line)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=1000, help="steps per episode at most")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--profile", action="store_true", help="where the exact renderer's step time goes")
    parser.add_argument("--profile-fast", action="store_true", help="cProfile of the fast renderer's steps")
    parser.add_argument("--top", type=int, default=15, help="functions listed by --profile")
    parser.add_argument("--drivers", action="store_true",
                        help="also time every env under closed-loop on-road / grass / off-playfield drivers")
    parser.add_argument("--driver-steps", type=int, default=1000, help="steps per driver episode at most")
    args = parser.parse_args()

    pinned = pin_to_one_core()
    import gymnasium
    import pygame

    print(f"envs: {Renderer.STOCK.env_id} (gymnasium {gymnasium.__version__}, pygame-ce {pygame.version.ver}) "
          f"vs {Renderer.EXACT.env_id} (exact) vs {Renderer.FAST.env_id} (fast); {pinned}")
    episodes = [(seed, record_actions(seed, args.steps)) for seed in args.seeds]
    print(f"episodes: seeds {args.seeds}, {sum(len(a) for _, a in episodes)} steps per repeat")
    for name in NAMES:
        run_episodes(name, episodes[:1])  # warm-up: imports, fonts, caches
    result = bench_step_rate(episodes, args.repeats)
    print()
    for clock, what in (("wall", "steps/s"), ("cpu", "steps per CPU second")):
        r = result[clock]
        print(f"{what:>20}: " + ", ".join(f"{n} {r[n]:6.1f}" for n in NAMES) + f" (medians of {args.repeats})")
        for n in NAMES[1:]:
            lo, hi = r[f"{n}_spread"]
            print(f"{'':>20}  {n} / stock: {r[f'{n}_ratio']:.2f}x (median of per-repeat ratios; "
                  f"min {lo:.2f}, max {hi:.2f})")
    if args.profile:
        profile_fast(episodes, args.top)
    if args.profile_fast:
        profile_renderer("fast", episodes, args.top)
    if args.drivers:
        bench_drivers(args.seeds, args.driver_steps, args.repeats)


if __name__ == "__main__":
    main()
