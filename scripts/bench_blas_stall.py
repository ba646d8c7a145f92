"""Why ldt keeps numpy's BLAS on one thread (ldt/core/blas.py): the stall, measured.

    python scripts/bench_blas_stall.py [--seconds 30] [--procs 2] [--busy 3]

Each mode runs `--procs` processes for `--seconds`, beside `--busy` busy-loop processes (an oversubscribed
machine, as in CI); each process repeats what train-vae's prior-sample figure does after a training step: a
torch forward/backward on 2 threads, then `fitted_gaussian_samples` (np.cov + multivariate_normal, whose SVD is
OpenBLAS's threaded gemm) on 64 latents of 256 dims. Prints each mode's iterations/s per process (min, median,
max over the processes): `openblas-default` (its own thread count) against `one-thread` (threadpoolctl's limit,
as ldt sets it). A process that never finishes an iteration prints 0.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import time


def _busy(stop) -> None:
    while not stop.is_set():
        pass


def _work(one_thread: bool, seconds: float, out) -> None:
    import numpy as np
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(2)
    if one_thread:
        threadpool_limits(limits=1, user_api="blas")
    # the figure's own code, without ldt's guard around it (the guard is what is being measured)
    rng = np.random.default_rng(0)
    m = torch.nn.Linear(256, 256)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        m(torch.randn(64, 256)).sum().backward()
        z = rng.normal(size=(64, 256))
        cov = np.cov(z, rowvar=False) + 1e-6 * np.eye(256)
        rng.multivariate_normal(z.mean(0), cov, size=16)
        n += 1
    out.put(n / (time.perf_counter() - t0))


def run_mode(one_thread: bool, seconds: float, procs: int, busy: int) -> list[float]:
    ctx = mp.get_context("spawn")
    stop, out = ctx.Event(), ctx.Queue()
    hogs = [ctx.Process(target=_busy, args=(stop,), daemon=True) for _ in range(busy)]
    workers = [ctx.Process(target=_work, args=(one_thread, seconds, out)) for _ in range(procs)]
    for p in hogs + workers:
        p.start()
    rates = []
    for p in workers:
        p.join(timeout=seconds * 4 + 60)  # a stalled SVD never returns: kill it and count it as 0
        if p.is_alive():
            p.kill()
            p.join()
    while not out.empty():
        rates.append(out.get())
    stop.set()
    for p in hogs:
        p.join()
    return rates + [0.0] * (procs - len(rates))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=30.0)
    p.add_argument("--procs", type=int, default=2)
    p.add_argument("--busy", type=int, default=3)
    args = p.parse_args()
    for name, one in (("openblas-default", False), ("one-thread", True)):
        r = run_mode(one, args.seconds, args.procs, args.busy)
        print(f"{name}: iterations/s per process min {min(r):.2f}, median {statistics.median(r):.2f}, "
              f"max {max(r):.2f} ({args.procs} processes, {args.busy} busy loops, {args.seconds:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
