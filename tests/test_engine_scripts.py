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
    costs = {"train_cpu_s_per_update": {"dt-bf16": 0.1, "bc-bf16": 0.1, "bc-mlp-k20": 0.05, "bc-mlp-k1": 0.02,
                                        "iql-k20": 0.2, "td3bc-k20": 0.1, "cql-k20": 1.0, "iql-k1": 0.02,
                                        "td3bc-k1": 0.01, "cql-k1": 0.2},
             "eval_cpu_s_per_step": {"dt-exact": 0.012, "dt-fast": 0.007},
             "data_stages_s": {"train-policy": 200.0, "collect": 4545.0, "train-vae": 600.0, "encode": 300.0},
             "data_cpu_s": 4130.0}
    stages = proj.stages(costs)
    cells = {name.split()[0]: c for name, c in stages}
    # the paper-data study's cells: 65 training runs, their validation and test cells, 5 behaviour rows
    assert len(cells["train"]) == 65 and len(cells["select-checkpoint"]) == 65 and len(cells["eval"]) == 65 + 5 + 16 + 5  # + the second draw: 16 headline runs, 5 behaviour rows
    assert len(cells["collect"]) == 303 and cells["collect"][0] == pytest.approx((4130.0 - 1100.0) / 303)
    # dt and dt-10% at 3 sizes x 3 seeds, dt-qdt at 303 x 3 seeds, dt-24k at 303 x 1 seed
    assert len(cells["select-target"]) == 3 * 3 * 2 + 3 + 1
    one = proj.project(1, 2, stages, 0.0)
    # one node: every stage is bound by its cell-seconds over the node's two slots, or its longest cell
    assert one == pytest.approx(sum(max(max(c), sum(c) / 2) for _, c in stages))
    many = proj.project(10_000, 2, stages, 0.0)
    assert many == pytest.approx(sum(max(c) for _, c in stages))  # the critical path: longest cell per stage
    assert proj.project(8, 2, stages, 0.0) < one and proj.project(8, 2, stages, 5.0) > proj.project(8, 2, stages, 0.0)
