"""The paper-scale study (`ldt benchmark --preset paper-data`, experiments/paper_data/preset.toml): its plan, its
estimate, its statistics, and the same cells end to end on a tiny dataset (`--preset study-tiny`)."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
from latent_data import pinned_latent
from results_text import without_cpu

from ldt.benchmark.study import EXPERIMENTS, cell_estimates, estimate, find_study, plan_study
from ldt.benchmark.study_report import paired_difference
from ldt.cli.main import build_verb_parser, main
from ldt.env.factory import draw_seeds
from ldt.env.factory import DEFAULT_VAL_SEED

FACTS = {"frames": 303_000, "seeds": list(range(303)), "best_return": 800.0, "behaviour": ["random", "pursuit"],
         "raw": "/data/raw"}
TEST_SEED = 777_000_001
PAPER_DATA, STUDY_TINY = find_study("paper-data"), find_study("study-tiny")


def _plan(tmp_path, study=PAPER_DATA):
    return {c.id: c for c in plan_study(tmp_path, study, FACTS, tmp_path / "data" / "latent", TEST_SEED)}


def _flag(argv, name):
    return argv[argv.index(name) + 1]


def test_every_planned_command_is_a_valid_ldt_command(tmp_path):
    for cell in _plan(tmp_path).values():
        parser, _ = build_verb_parser(cell.argv[0])
        parser.parse_args(cell.argv[1:])  # argparse exits on an unknown flag or a bad value


def test_the_study_plans_each_chain_on_validation_then_test_and_the_prefixes_for_the_curve(tmp_path):
    cells = _plan(tmp_path)
    # 60 and 150 are the first episodes of the 303: the same episodes, in order
    assert _flag(cells["subset/e60"].argv, "--split") == "e60=0-59"
    assert _flag(cells["subset/e150"].argv, "--split") == "e150=0-149"
    assert "subset/e303" not in cells
    for size in (60, 150, 303):  # the scaling methods at every size, 3 training seeds each (the peers 2 below 303)
        for name in ("dt", "dt-10%", "bc", "bc-10%", "td3bc-k20", "iql-k20"):
            seeds = 3 if size == 303 or name in ("dt", "dt-10%", "bc", "bc-10%") else 2
            for seed in range(seeds):
                assert f"eval/{name}/e{size}/seed{seed}" in cells, (name, size, seed)
            assert f"eval/{name}/e{size}/seed{seeds}" not in cells
    assert "eval/cql-k20/e60/seed0" not in cells and "eval/cql-k20/e303/seed0" in cells
    assert "eval/iql-k1/e303/seed0" in cells and "eval/iql-k1/e303/seed1" not in cells
    for cid, cell in cells.items():
        if cid.startswith("train/"):
            assert _flag(cell.argv, "--snapshots") == "4"
            tag = cid[len("train/"):]
            assert cells[f"select/{tag}"].deps == (cid,)
            ev = cells[f"eval/{tag}"]
            assert _flag(ev.argv, "--policy").endswith("/selected") and _flag(ev.argv, "--seed") == str(TEST_SEED)
            want = f"target/{tag}" if tag.split("/")[0] in ("dt", "dt-qdt", "dt-24k", "dt-10%") else f"select/{tag}"
            assert ev.deps == (want,)
            size = int(tag.split("/")[1][1:])
            assert _flag(ev.argv, "--episodes") == ("30" if size == 303 else "15")
        if cid.startswith(("select/", "target/")):
            assert "--seed" not in cell.argv  # validation seeds: the verbs' default base, never the test seeds
            assert _flag(cell.argv, "--renderer") == "fast"
    # the peers see the transformers' 20 latents; their K = 1 rows are the ablation
    assert _flag(cells["train/iql-k20/e303/seed0"].argv, "--context") == "20"
    assert _flag(cells["train/bc-mlp-k20/e303/seed0"].argv, "--stack") == "20"
    assert "--context" not in cells["train/iql-k1/e303/seed0"].argv
    # the long DT: one seed, 8x the updates, the same snapshots (log-spaced up to its 24,000) and target search
    assert _flag(cells["train/dt-24k/e303/seed0"].argv, "--steps") == "24000" and "train/dt-24k/e303/seed1" not in cells
    assert cells["eval/dt-24k/e303/seed0"].deps == ("target/dt-24k/e303/seed0",)
    # the filtered DT: the DT's flags on filtered BC's episodes, its target chosen on validation
    ft = cells["train/dt-10%/e303/seed2"].argv
    assert ft[:2] == ["train", "dt"] and _flag(ft, "--top-percent") == "10"
    assert _flag(cells["train/dt-10%/e60/seed0"].argv, "--dataset").endswith("subsets/e60/e60")
    # LeRobot's ACT: lerobot-train on the raw frames the latents encode, its snapshots chosen and tested alike
    act = cells["train/act/e303/seed2"].argv
    assert act[:2] == ["train-lerobot", "act"] and _flag(act, "--dataset") == "/data/raw"
    assert _flag(act, "--snapshots") == "4" and _flag(act, "--batch-size") == "16"
    assert _flag(cells["eval/act/e303/seed2"].argv, "--policy") == f"lerobot:{tmp_path}/runs/e303/act/seed2/selected"
    assert "eval/act/e60/seed0" not in cells and "eval/act/e303/seed3" not in cells
    # the relabelled DT trains on the relabelling of the full data, which only it needs
    assert _flag(cells["train/dt-qdt/e303/seed0"].argv, "--dataset").endswith("relabelled/e303")
    assert cells["relabel/e303"].deps == () and "relabel/e60" not in cells and "train/dt-qdt/e60/seed0" not in cells
    assert _flag(cells["train/bc/e150/seed1"].argv, "--dataset").endswith("subsets/e150/e150")
    # the headline rows and every behaviour row get a second draw of 50 test seeds, at the full size only
    more = cells["more/dt-10%/e303/seed1"].argv
    assert _flag(more, "--episodes") == "50" and _flag(more, "--seed") == str(TEST_SEED + 1)
    assert _flag(more, "--out").endswith("/eval-more/e303/dt-10%/seed1.json")
    assert cells["more/dt-10%/e303/seed1"].deps == ("target/dt-10%/e303/seed1",)
    assert cells["more/act/e303/seed2"].deps == ("select/act/e303/seed2",)
    assert {c.split("/")[1] for c in cells if c.startswith("more/") and "/behaviour/" not in c} == {
        "dt", "bc", "bc-10%", "dt-10%", "dt-24k", "act"}
    assert "more/dt/e150/seed0" not in cells and "more/behaviour/random" in cells
    # validation and test never share a seed
    assert not set(draw_seeds(TEST_SEED, 30)) & set(draw_seeds(DEFAULT_VAL_SEED, 4))


def test_a_side_question_asking_for_a_second_draw_is_refused(tmp_path):
    from dataclasses import replace

    from ldt.benchmark.study import StudyMethod

    side = StudyMethod("iql-k1", "iql", batch_size=256, steps=4000, seeds=1, side=True, more_tests=True)
    with pytest.raises(ValueError, match="iql-k1: a side question gets no second draw"):
        _plan(tmp_path, replace(STUDY_TINY, methods=[side]))


def test_the_estimate_is_updates_times_cost_plus_episodes_times_steps(tmp_path):
    costs = {"train_cpu_s_per_update": {"dt-bf16": 0.1, "bc-bf16": 0.2, "dt": 0.1, "bc": 0.2, "bc-mlp-k20": 0.0, "iql-k20": 0.01,
                                        "td3bc-k20": 0.0, "cql-k20": 0.0},
             "eval_cpu_s_per_step": {"dt-exact": 0.002, "dt-fast": 0.001}, "data_cpu_s": 100.0}
    est = estimate(STUDY_TINY, costs)
    # dt at 4 and 8 episodes (1 seed, 6 updates), iql-k3 at 8 (8 updates); episodes cut at 30 steps
    assert est["runs"] == 3
    assert est["cpu_s"]["train"] == round(2 * 6 * 0.1 + 8 * 0.01)
    assert math.isclose(est["total_cpu_h"] * 3600, 2 * 6 * 0.1 + 8 * 0.01            # train
                        + 3 * 2 * 1 * 30 * 0.001                                      # 2 snapshots x 1 val episode
                        + 2 * 2 * 1 * 30 * 0.001                                      # dt's 2 target candidates
                        + (3 + 2 + 3) * 30 * 0.002                                    # test: full 3, scaling 2
                        + 2 * 30 * 0.002                                              # dt's 2 more at full size
                        + 5 * (3 + 2) * 30 * 0.002 + 100.0, rel_tol=1e-9)             # behaviour rows, data
    cells = cell_estimates(STUDY_TINY, costs, ["random"])
    assert cells["more/dt/e8/seed0"] == pytest.approx(2 * 30 * 0.002) and "more/dt/e4/seed0" not in cells
    assert cells["more/behaviour/random"] == pytest.approx(2 * 30 * 0.002)


def test_paired_difference_pairs_by_test_seed_and_averages_training_seeds():
    ref = {"seeds": [1, 2, 3, 4, 5, 6], "returns": [100.0, 200.0, 300.0, 400.0, 500.0, 600.0]}
    # two training seeds, listed in different seed orders: each test seed's mean minus the reference on it
    per_seed = [[110.0, 190.0, 330.0, 420.0, 480.0, 640.0], [640.0, 480.0, 420.0, 330.0, 190.0, 110.0]]
    seeds_list = [[1, 2, 3, 4, 5, 6], [6, 5, 4, 3, 2, 1]]
    d = paired_difference(per_seed, seeds_list, ref)
    assert d["n"] == 6 and d["mean"] == pytest.approx(np.mean([10, -10, 30, 20, -20, 40]))
    assert d["ci"][0] < d["mean"] < d["ci"][1]
    same = paired_difference([ref["returns"]], [ref["seeds"]], ref)
    assert same["mean"] == 0.0


@pytest.fixture(scope="module")
def tiny_latent(tmp_path_factory):
    return pinned_latent(tmp_path_factory.mktemp("study"), [40, 30, 50, 25, 35, 45, 30, 40])


@pytest.mark.slow
def test_study_tiny_runs_every_stage_and_a_rerun_redoes_nothing(tiny_latent, tmp_path, capsys):
    out = tmp_path / "study"
    argv = ["benchmark", "--preset", "study-tiny", "--dataset", str(tiny_latent), "--out", str(out), "--workers", "2"]
    assert main(argv) == 0
    results = (out / "results.md").read_text()
    for row in ("| random (behaviour) |", "| dt |", "| iql-k3 |"):
        assert row in results
    # dt at the full size: its 3 test episodes and the 2 of the second draw, paired with the behaviour row's 5
    assert "| dt | 1 × 5 |" in results and "4 episodes | 8 episodes" in results and "| iql-k3 | 1 × 3 |" in results
    more = json.loads((out / "eval-more" / "e8" / "dt" / "seed0.json").read_text())
    assert more["seeds"] == draw_seeds(TEST_SEED + 1, 2) and not set(more["seeds"]) & set(draw_seeds(TEST_SEED, 3))
    assert json.loads((out / "eval-more" / "behaviour" / "random.json").read_text())["episodes"] == 2
    curve = json.loads((out / "runs" / "e8" / "dt" / "seed0" / "validation.json").read_text())
    assert curve["steps"] == [3, 6] and curve["chosen_step"] in (3, 6)
    selected = json.loads((out / "runs" / "e8" / "dt" / "seed0" / "selected" / "config.json").read_text())
    assert selected["checkpoint_search"]["chosen_step"] == curve["chosen_step"] and selected["target_search"]
    ev = json.loads((out / "eval" / "e8" / "iql-k3" / "seed0.json").read_text())
    assert ev["episodes"] == 3 and ev["seeds"] == draw_seeds(TEST_SEED, 3)
    records = [json.loads(p.read_text()) for p in (out / "cells").glob("*.json")]
    assert len(records) == 15 and all(r["cpu_seconds"] > 0 for r in records)
    assert (out / "figures" / "data_scaling.png").stat().st_size > 1000
    assert (out / "figures" / "returns.png").stat().st_size > 1000 and "| dt | 5 |" in results  # 3 + 2 episodes

    # the same command again: every cell is recorded, nothing reruns, the same table
    shutil.rmtree(out / "logs")
    capsys.readouterr()
    assert main(argv) == 0
    assert not list(out.glob("logs/*.log"))  # no cell ran: a cell's log is written when it runs
    assert (out / "results.md").read_text() == results
    assert "done in an earlier run" in capsys.readouterr().out
    # scripts/study_results.py rewrites the same results.md from the cells alone
    from clirun import load_script

    (out / "results.md").unlink()
    assert load_script("study_results").main([str(out), "--preset", "study-tiny", "--dataset", str(tiny_latent)]) == 0
    assert (out / "results.md").read_text() == results

    # the next machine session: finished rows travel as results only (scripts/study_state.py), the same command
    # in an empty folder redoes the data preparation and none of them
    state = load_script("study_state")
    # dt's second draw of tests as if added to the plan after its row was saved (no weights travel with it)
    ledger_more = out / "cells" / "more__dt__e8__seed0.json"
    ledger_more.unlink()
    (out / "eval-more" / "e8" / "dt" / "seed0.json").unlink()
    assert state.save(out, tmp_path / "state") == 0
    assert not list((tmp_path / "state").rglob("*.safetensors")) and not (tmp_path / "state" / "subsets").exists()
    # a finished cell whose record stays behind (the prefix, remade next time) leaves its CPU as an earlier attempt
    carried = json.loads((tmp_path / "state" / "engine" / "attempts" / "subset__e4.json").read_text())
    assert carried == {"earlier": [json.loads((out / "cells" / "subset__e4.json").read_text())["cpu_seconds"]]}
    assert carried["earlier"][0] > 0
    fresh = tmp_path / "fresh"
    assert state.restore(tmp_path / "state", fresh) == 0
    # named by its file this time: benchmark.json records the study's name, so the file resumes the name's folder
    by_file = [*argv[:2], str(EXPERIMENTS / "study_tiny" / "preset.toml"), *argv[3:-4]]
    assert main([*by_file, "--out", str(fresh), "--workers", "2"]) == 0
    ran = sorted(p.stem for p in fresh.glob("logs/*.log"))
    # the 60-episode-style prefix is remade; every finished chain is kept, but dt's at 8 episodes retrains for
    # the tests it still owes (its first tests stay recorded) and gives the same checkpoint and returns
    assert ran == ["more__dt__e8__seed0", "select__dt__e8__seed0", "subset__e4", "target__dt__e8__seed0",
                   "train__dt__e8__seed0"], ran
    assert "its chain retrains" in capsys.readouterr().out
    remade = json.loads((fresh / "cells" / "subset__e4.json").read_text())
    assert remade["earlier_attempts_cpu_seconds"] == carried["earlier"]
    assert remade["cpu_seconds"] > carried["earlier"][0]  # every attempt since the first start
    # the same rows (the CPU total differs by the remade prefix's seconds, a retrained row's CPU-h by its retraining)
    assert without_cpu((fresh / "results.md").read_text()) == without_cpu(results)


def test_results_put_each_finished_stage_beside_its_estimate():
    from ldt.benchmark.study_report import cpu_lines

    costs = {"train_cpu_s_per_update": {"dt-bf16": 0.5, "dt": 0.5, "iql-k20": 0.1},
             "eval_cpu_s_per_step": {"dt-exact": 0.01, "dt-fast": 0.005}}
    est = cell_estimates(STUDY_TINY, costs, behaviour=["random"])
    assert est["train/dt/e4/seed0"] == 6 * 0.5 and est["eval/dt/e4/seed0"] == 2 * 30 * 0.01
    assert est["target/dt/e8/seed0"] == 2 * 1 * 30 * 0.005 and "target/iql-k3/e8/seed0" not in est
    assert est["eval/behaviour/random"] == 3 * 30 * 0.01
    lines = cpu_lines({"train/dt/e4/seed0": 6.0, "train/dt/e8/seed0": 3.0, "eval/behaviour/random": 0.9,
                       "subset/e4": 2.0}, est)
    rows = {line.split(" | ")[0].strip("| "): line for line in lines[2:]}
    assert rows["train"].endswith("| 2 | 0.00 | 0.00 | 1.50 |")  # 9 CPU-s actual for 6 estimated
    assert "| eval/behaviour | 1 |" in rows["eval/behaviour"] and rows["eval/behaviour"].endswith("| 1.00 |")
    assert rows["subset"].endswith("| – |")  # no estimate for the preparation cells


def test_a_lerobot_row_runs_at_the_full_size_only(tmp_path):
    # its raw frames exist at the study's full size; the prefixes are latent subsets
    from dataclasses import replace

    from ldt.benchmark.study import StudyMethod

    bad = replace(PAPER_DATA, methods=[StudyMethod("act", "act", 16, 4000, 3, trainer="lerobot", sizes=(60, 303))])
    with pytest.raises(ValueError, match="full size only, not 60 episodes"):
        _plan(tmp_path, bad)


def test_failures_are_episodes_below_half_the_best_behaviour_median_and_cpu_is_per_row(tmp_path):
    from ldt.benchmark.study_report import distribution_lines, method_row

    best = {"name": "pursuit", "returns": [600.0, 640.0, 700.0]}   # median 640: failures below 320
    dt = {"name": "dt", "returns": [[10.0, 700.0], [319.0, 900.0]], "seeds_list": [[1, 2], [1, 2]]}
    rows = {line.split(" | ")[0].strip("| "): line.split(" | ") for line in distribution_lines([dt], [best], best)[4:]}
    assert rows["dt"][1] == "4" and rows["dt"][5] == "50%" and rows["dt"][6] == "800.0 |"
    assert rows["pursuit"][5] == "0%"
    assert distribution_lines([dt], [], None) == []
    # dt's CPU-seconds are its own cells', not dt-qdt's (whose ids contain "dt/e303/")
    from ldt.benchmark.study import eval_path

    m = next(m for m in PAPER_DATA.methods if m.name == "dt")
    for seed in range(3):
        path = eval_path(tmp_path, m, 303, seed)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"returns": [1.0, 2.0, 3.0], "seeds": [1, 2, 3]}))
    ledger = {"train/dt/e303/seed0": 10.0, "eval/dt/e303/seed0": 5.0, "train/dt-qdt/e303/seed0": 100.0,
              "train/dt/e60/seed0": 1000.0}
    assert method_row(tmp_path, PAPER_DATA, m, 303, ledger)["cpu_s"] == 15.0


def test_a_row_pools_its_second_draw_only_once_every_training_seed_has_it(tmp_path):
    from ldt.benchmark.study_report import row_tests

    paths = [tmp_path / "eval" / "e303" / "dt" / f"seed{s}.json" for s in (0, 1)]
    for s, p in enumerate(paths):
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps({"seeds": [1, 2], "returns": [10.0 + s, 20.0 + s]}))
    assert row_tests(tmp_path, [*paths, tmp_path / "eval" / "e303" / "dt" / "seed2.json"]) is None  # untested
    more = [tmp_path / "eval-more" / "e303" / "dt" / f"seed{s}.json" for s in (0, 1)]
    more[0].parent.mkdir(parents=True)
    more[0].write_text(json.dumps({"seeds": [7, 8], "returns": [70.0, 80.0]}))
    # one seed's second draw: the row stays on the seeds every training seed ran
    assert [r["seeds"] for r in row_tests(tmp_path, paths)] == [[1, 2], [1, 2]]
    more[1].write_text(json.dumps({"seeds": [7, 8], "returns": [71.0, 81.0]}))
    rows = row_tests(tmp_path, paths)
    assert [r["seeds"] for r in rows] == [[1, 2, 7, 8]] * 2 and rows[1]["returns"] == [11.0, 21.0, 71.0, 81.0]


def test_the_table_shows_each_paired_difference_with_its_half_width():
    from ldt.benchmark.study_report import headline_lines
    from ldt.benchmark.statistics import summarise

    seeds = list(range(1, 11))
    ref = [600.0 + 10 * k for k in range(10)]
    best = {"name": "pursuit", "returns": ref, "seeds": seeds, "summary": summarise([ref])}
    mine = [[r - 100.0 + (5 if k % 2 else -5) for k, r in enumerate(ref)]] * 2
    row = {"name": "dt", "returns": mine, "seeds_list": [seeds, seeds], "summary": summarise(mine),
           "chosen": [1500, 3000], "rising": [False, True], "steps": 3000, "cpu_s": 7200.0}
    line = headline_lines([row], [best], best)[-1]
    cells = line.split(" | ")
    diff = paired_difference(mine, [seeds, seeds], best)
    assert cells[5] == (f"{diff['mean']:+.1f} [{diff['ci'][0]:+.1f}, {diff['ci'][1]:+.1f}] "
                        f"(±{(diff['ci'][1] - diff['ci'][0]) / 2:.0f})")
    assert diff["mean"] == pytest.approx(-100.0) and cells[7] == "1500, 3000↑ (of 3000)" and line.endswith("| 2.00 |")
    assert cells[6] == "0.84"  # 1 - 100 / 645, the best policy's mean on the same seeds
    # a best policy tested on more seeds than the row (its second draw): the ratio is still on the shared seeds
    wider = {**best, "returns": [*ref, *[2000.0] * 10], "seeds": [*seeds, *range(11, 21)]}
    wider["summary"] = summarise([wider["returns"]])
    assert headline_lines([row], [wider], wider)[-1].split(" | ")[6] == "0.84"


@pytest.mark.slow
def test_the_scaling_curve_compares_every_size_on_the_test_seeds_they_share():
    from ldt.benchmark.study_report import scaling_lines, scaling_rows
    from ldt.benchmark.statistics import summarise

    def row(name, size, seeds_list, returns):
        return {"name": name, "size": size, "seeds_list": seeds_list, "returns": returns,
                "summary": summarise(returns)}

    best = {"name": "pursuit", "seeds": [1, 2, 3, 4, 5], "returns": [600.0, 700.0, 800.0, 0.0, 0.0]}
    rows = [row("dt", 60, [[3, 1, 2]] * 2, [[310.0, 110.0, 210.0], [330.0, 130.0, 230.0]]),
            # the full size ran more seeds (4 and 5: hard tracks the smaller sizes never saw)
            row("dt", 303, [[1, 2, 3, 4, 5]], [[500.0, 600.0, 700.0, -50.0, -50.0]]),
            row("act", 303, [[1, 2, 3, 4, 5]], [[0.0] * 5])]
    curve, seeds = scaling_rows(rows, ["dt"], best)
    assert sorted(seeds) == [1, 2, 3] and [r["size"] for r in curve] == [60, 303]
    assert curve[0]["summary"].mean == pytest.approx(220.0) and curve[1]["summary"].mean == pytest.approx(600.0)
    lines = scaling_lines(curve, [60, 303], best, seeds)
    assert "pursuit, the best behaviour policy: 700.0 on them" in lines[0]
    # 60: seed means 210 and 230, Δ -490 and -470 on every track: the two-level CI draws both seeds (1/4), one
    # of each or the other twice, so it spans the seeds, [-490, -470]; 303: -100 on each of the shared seeds
    assert lines[-1].startswith("| dt | 220.0 ± 14.1 (2 seeds), Δ -480 [-490, -470] | 600.0 ± 0.0 (1 seed), Δ -100")


def test_the_selection_table_puts_validation_at_the_chosen_snapshot_beside_test():
    from ldt.benchmark.study_report import selection_lines
    from ldt.benchmark.statistics import summarise

    curves = [{"steps": [1, 2], "means": [500.0, 700.0], "chosen_step": 2},
              {"steps": [1, 2], "means": [650.0, 600.0], "chosen_step": 1}]
    row = {"name": "dt", "curves": curves, "summary": summarise([[400.0, 420.0], [380.0, 400.0]])}
    assert selection_lines([row], 4)[-1] == "| dt | 675.0 | 400.0 | -275.0 |"
    assert len(selection_lines([{**row, "curves": [curves[0], {}]}], 4)) == 2  # an unfinished choice: no row


def test_rows_are_paired_against_filtered_bc_by_test_seed():
    from ldt.benchmark.study_report import as_reference, versus_lines
    from ldt.benchmark.statistics import summarise

    def row(name, returns, seeds):
        return {"name": name, "returns": returns, "seeds_list": seeds, "summary": summarise(returns)}

    bc10 = row("bc-10%", [[700.0, 800.0, 600.0], [720.0, 780.0, 640.0]], [[1, 2, 3], [3, 2, 1]])
    ref = as_reference(bc10)  # per test seed: 1 -> (700 + 640) / 2, 2 -> 790, 3 -> (600 + 720) / 2
    assert dict(zip(ref["seeds"], ref["returns"])) == {1: 670.0, 2: 790.0, 3: 660.0}
    dt = row("dt", [[670.0, 690.0, 560.0]], [[1, 2, 3]])
    lines = versus_lines([bc10, dt])
    assert lines[-1].startswith("| dt | -66.7 [") and lines[-1].endswith("] (3) |")  # 0, -100, -100 on 3 seeds
    assert lines[-2] == "| bc-10% | – |" and len(lines) == 6
    assert versus_lines([dt]) == []  # no filtered BC row yet: no section
    # a second reference (a LeRobot row) is a second column; a row with more test seeds pairs on the shared ones
    act = row("act", [[600.0, 700.0, 500.0, 100.0]], [[1, 2, 3, 4]])
    two = versus_lines([bc10, dt, act], ("bc-10%", "act"))
    assert two[2] == "| method | Δ vs bc-10% [95% CI] (n) | Δ vs act [95% CI] (n) |"
    dt_line = next(x for x in two if x.startswith("| dt |")).split(" | ")
    assert dt_line[1].startswith("-66.7 [") and dt_line[2].startswith("+40.0 [") and dt_line[2].endswith("(3) |")
    assert next(x for x in two if x.startswith("| act |")).split(" | ")[1].endswith("(3)")


def test_the_study_runs_the_table_then_the_curve_then_the_side_questions(tmp_path):
    from ldt.benchmark.study_run import _chunks

    cells = list(_plan(tmp_path).values())
    chunks = _chunks(PAPER_DATA, cells)
    assert sorted(c.id for chunk in chunks for c in chunk) == sorted(c.id for c in cells)  # each cell once
    when = {}  # (method, size) -> the chunk its chain runs in
    for i, chunk in enumerate(chunks[1:]):
        for c in chunk:
            if c.id.startswith("train/"):
                when[(c.id.split("/")[1], int(c.id.split("/")[2][1:]))] = i
    side = {"cql-k20", "td3bc-k1", "iql-k1", "cql-k1", "bc-mlp-k1"}  # dt-24k answers the headline's question
    main_rows = sorted((i, -size) for (name, size), i in when.items() if name not in side)
    assert max(i for i, s in main_rows if s == -303) < min(i for i, s in main_rows if s != -303)  # the table first
    assert max(i for i, _ in main_rows) <= min(i for (n, _), i in when.items() if n in side)
    assert when[("dt-24k", 303)] <= when[("act", 303)] < when[("dt", 150)]
    # then the curve a method at a time, in the preset's order: a study stopped part-way has whole curves
    for name in ("dt", "bc", "bc-10%", "dt-10%", "td3bc-k20", "iql-k20"):
        assert when[(name, 150)] == when[(name, 60)]
    assert when[("dt", 60)] < when[("bc", 150)] < when[("dt-10%", 150)] < when[("iql-k20", 150)]
    # the second draw of tests: one chunk after the full-size table (its checkpoints still on this machine),
    # before the smaller sizes
    (k,) = [i for i, chunk in enumerate(chunks[1:]) if any(c.id.startswith("more/") for c in chunk)]
    assert all(c.id.startswith("more/") for c in chunks[1 + k]) and len(chunks[1 + k]) == 5 * 3 + 1 + 2  # + behaviour
    assert max(i for i, s in main_rows if s == -303) < k < min(i for i, s in main_rows if s != -303)


def test_only_a_restored_chain_without_weights_is_reopened(tmp_path):
    from ldt.benchmark.cells import Ledger
    from ldt.benchmark.study_run import reopen_unweighted

    cells = _plan(tmp_path)
    ledger, run = Ledger(tmp_path), tmp_path / "runs" / "e303" / "act" / "seed0"
    (run / "snapshots" / "step-0001000").mkdir(parents=True)
    ledger.record(cells["train/act/e303/seed0"], 1.0, 1.0)
    everything = list(cells.values())
    assert reopen_unweighted(tmp_path, everything, ledger) == []  # trained, select still to run: not stuck
    ledger.record(cells["select/act/e303/seed0"], 1.0, 1.0)
    (run / "selected").mkdir()
    assert reopen_unweighted(tmp_path, everything, ledger) == []  # its snapshots are here: nothing to retrain
    shutil.rmtree(run / "snapshots")  # as scripts/study_state.py restores it: results, no weights
    (run / "validation.json").write_text("{}")
    assert reopen_unweighted(tmp_path, everything, ledger) == ["act/e303/seed0"]
    assert not run.exists() and not ledger.done("train/act/e303/seed0") and not ledger.done("select/act/e303/seed0")
    assert (tmp_path / "engine" / "reopened" / "act" / "e303" / "seed0" / "run" / "validation.json").is_file()


@pytest.mark.slow
def test_the_history_table_pairs_each_peer_at_k1_with_its_longest_stack_at_the_same_training_seed():
    from ldt.benchmark.study_report import history_lines
    from ldt.benchmark.statistics import summarise

    def row(name, returns, seeds):
        return {"name": name, "returns": returns, "seeds_list": seeds, "summary": summarise(returns)}

    rows = [row("iql-k20", [[500.0, 600.0, 700.0, 900.0], [0.0, 0.0, 0.0, 0.0]], [[1, 2, 3, 4], [4, 3, 2, 1]]),
            row("iql-k1", [[100.0, 300.0, 200.0]], [[1, 3, 2]]),  # fewer test seeds: paired on the 3 shared
            row("dt-24k", [[1.0, 2.0, 3.0]], [[1, 2, 3]]),  # not a stack length: no row
            row("cql-k20", [[1.0, 2.0, 3.0]], [[1, 2, 3]])]  # no K = 1 row yet: no row
    lines = history_lines(rows)
    assert len(lines) == 3 and lines[0].startswith("| peer | training seeds (each K) | K = 1 | K |")
    # seed 0 of K = 20 only: 500 - 100, 600 - 200, 700 - 300 on seeds 1, 2, 3 -> +400 on each
    assert lines[2] == "| iql | 1 | 200.0 | K = 20: 600.0 | +400.0 [+400.0, +400.0] (3) |"
    assert history_lines(rows[2:]) == []
    # with a second seed at K = 1 too, each side is its mean over both seeds on each test seed
    rows[1] = row("iql-k1", [[100.0, 300.0, 200.0], [300.0, 100.0, 0.0]], [[1, 3, 2], [1, 2, 3]])
    # K = 20: seed 1 -> (500+0)/2, seed 2 -> (600+0)/2, seed 3 -> (700+0)/2; K = 1: 200, 100, 200
    line = history_lines(rows)[2]
    assert line.startswith("| iql | 2 | 166.7 | K = 20: 300.0 | +133.3 [") and line.endswith("] (3) |"), line



def test_the_history_study_trains_each_peer_at_k20_and_k1_with_paper_data_budgets_and_tests(tmp_path):
    cells, full = _plan(tmp_path, find_study("paper-history")), _plan(tmp_path / "full")
    peers = ("bc-mlp", "td3bc", "iql", "cql")
    trains = sorted(c for c in cells if c.startswith("train/"))
    # TD3+BC at 3 training seeds (each K alike), the others at one
    assert trains == sorted(f"train/{p}-k{k}/e303/seed{s}" for p in peers for k in (1, 20)
                            for s in range(3 if p == "td3bc" else 1))
    for p in peers:
        k20, k1 = cells[f"train/{p}-k20/e303/seed0"].argv, cells[f"train/{p}-k1/e303/seed0"].argv
        assert ("--stack" if p == "bc-mlp" else "--context") in k20 and "20" in k20
        assert "--stack" not in k1 and "--context" not in k1
        # the same budget as paper-data's row of that name (CQL: half of it, both rows alike), the same tests
        assert _flag(k20, "--steps") == _flag(k1, "--steps") and _flag(k20, "--batch-size") == _flag(k1, "--batch-size")
        for name in (f"{p}-k20", f"{p}-k1"):
            mine, theirs = cells[f"train/{name}/e303/seed0"].argv, full[f"train/{name}/e303/seed0"].argv
            share = 2 if p == "cql" else 1
            assert int(_flag(mine, "--steps")) * share == int(_flag(theirs, "--steps"))
            assert _flag(mine, "--batch-size") == _flag(theirs, "--batch-size")
            ev = cells[f"eval/{name}/e303/seed0"].argv
            assert _flag(ev, "--seed") == str(TEST_SEED) and _flag(ev, "--episodes") == "30"
