"""Issue 22's measurement scripts' own arithmetic: bench_engine's ratios and project_study's cost model."""

from __future__ import annotations

import pytest
from clirun import load_script


def test_bench_engine_ratios_per_round():
    bench = load_script("bench_engine")
    walls = [{"pool-w1": 100, "pool-w2": 60, "engine-w1": 105, "engine-w2": 66},
             {"pool-w1": 90, "pool-w2": 50, "engine-w1": 90, "engine-w2": 50}]
    rounds = [{f"{verb}-{k}": {"wall_s": v, "cpu_s": 0.0} for verb in ("collect", "eval") for k, v in w.items()}
              for w in walls]
    s = bench.summarise(rounds)["collect"]
    assert s["overhead_w2"]["min"] == pytest.approx(1.0) and s["overhead_w2"]["max"] == pytest.approx(1.1)
    assert s["overhead_w1"]["median"] == pytest.approx((1.05 + 1.0) / 2)
    assert s["scaling_efficiency_pool"]["min"] == pytest.approx(100 / 60 / 2)
    assert s["scaling_efficiency_engine"]["max"] == pytest.approx(90 / 50 / 2)


def test_project_study_cost_model():
    proj = load_script("project_study")
    stages = proj.stages(6.0)
    cells = {name.split()[0]: c for name, c in stages}
    assert len(cells["train"]) == 27 and len(cells["collect"]) == 303 and len(cells["eval"]) == 32
    one = proj.project(1, 2, 6.0, 0.0)
    # one node: every stage is bound by its cell-seconds over the node's two slots, or its longest cell
    assert one == pytest.approx(sum(max(max(c), sum(c) / 2) for _, c in stages))
    many = proj.project(10_000, 2, 6.0, 0.0)
    assert many == pytest.approx(sum(max(c) for _, c in stages))  # the critical path: longest cell per stage
    assert proj.project(8, 2, 6.0, 0.0) < one and proj.project(8, 2, 6.0, 5.0) > proj.project(8, 2, 6.0, 0.0)
