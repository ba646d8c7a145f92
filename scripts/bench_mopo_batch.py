"""What mopo's batch costs with its model buffer joined once a round (ldt.training.mopo.ModelRollouts) against
joining the rounds on every batch (how it was first written), in one process, interleaved.

    python scripts/bench_mopo_batch.py [--rounds 5] [--per-round 10000] [--dim 256] [--batch 128] [--repeats 5]

The cpu preset keeps 5 rounds of 2,000 dreams x 5 steps (50,000 transitions of 256-dim latents). Prints each
repeat's ms per batch both ways and the ratio, then the median [min, max] of the ratio.
"""

from __future__ import annotations

import argparse
import time
from types import SimpleNamespace

import numpy as np


def main(argv: list[str] | None = None) -> int:
    from ldt.training.mopo import _KEYS, ModelRollouts

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for name, default in (("rounds", 5), ("per-round", 10_000), ("dim", 256), ("batch", 128), ("repeats", 5),
                          ("calls", 50)):
        p.add_argument(f"--{name}", type=int, default=default)
    a = p.parse_args(argv)
    rng = np.random.default_rng(0)
    n, d = a.per_round, a.dim
    rounds = [{"obs": rng.normal(size=(n, d)).astype(np.float32), "act": rng.random((n, 3), np.float32),
               "rew": rng.random(n, np.float32), "next": rng.normal(size=(n, d)).astype(np.float32),
               "term": np.zeros(n, np.float32)} for _ in range(a.rounds)]
    buffer = ModelRollouts.__new__(ModelRollouts)  # the buffer alone: no world model or data needed to time it
    buffer.config = SimpleNamespace(real_ratio=0.0, retain=a.rounds)  # every row dreamt
    buffer._keep(rounds)

    def joined_each_time():
        buffer.pool = {k: np.concatenate([r[k] for r in buffer.rounds]) for k in _KEYS}
        return buffer.batch(None, a.batch)

    ratios = []
    for rep in range(a.repeats):
        times = []
        for fn in (joined_each_time, lambda: buffer.batch(None, a.batch)):
            t = time.process_time()
            for _ in range(a.calls):
                fn()
            times.append((time.process_time() - t) / a.calls * 1e3)
        ratios.append(times[0] / times[1])
        print(f"repeat {rep}: joined each batch {times[0]:.2f} ms, joined once a round {times[1]:.3f} ms, "
              f"ratio {ratios[-1]:.0f}")
    print(f"ratio median {np.median(ratios):.0f} [{min(ratios):.0f}, {max(ratios):.0f}] over {a.repeats} repeats")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
