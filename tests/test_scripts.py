"""The measurement scripts' own logic: the VAE seed band's verdicts and the ablation's reuse of a benchmark."""

from __future__ import annotations

import json

import numpy as np
import pytest
from clirun import load_script
from latent_data import write_latent_dataset


def test_vae_seed_band_verdicts():
    summarise = load_script("vae_seeds").summarise
    rows = [{"psnr": 32.0, "ssim": 0.95, "ae_phase_psnr": 31.5}, {"psnr": 32.6, "ssim": 0.94, "ae_phase_psnr": 32.0},
            {"psnr": 31.4, "ssim": 0.93, "ae_phase_psnr": None}]
    s = summarise(rows)
    assert s["psnr_mean"] == pytest.approx(32.0) and s["psnr_std"] == pytest.approx(0.6)
    assert s["within_1db_of_mean"] and s["never_1db_below_ae_phase"]
    # one seed 1.5 dB under the mean, one 1.2 dB under its own AE phase: both bars fail
    s = summarise([*rows[:2], {"psnr": 29.9, "ssim": 0.9, "ae_phase_psnr": 31.1}])
    assert not s["within_1db_of_mean"] and not s["never_1db_below_ae_phase"]


def test_dream_vs_real_regret_and_ranks_for_plain_and_expected_dream_returns():
    summarise = load_script("dream_vs_real").summarise
    runs = [{"name": "a", "steps": [1, 2, 3], "dream": [1, 2, 3], "dream_expected": [3, 2, 1], "val": [1, 3, 2],
             "test": [10, 20, 30]},
            {"name": "b", "steps": [1, 2, 3], "dream": [3, 1, 2], "dream_expected": [1, 2, 3], "val": [1, 2, 3],
             "test": [5, 6, 7]}]
    s = summarise(runs)
    # a: the plain dream picks the best snapshot (0 lost), the expected one the worst (20); b: 7 - 5 = 2, and 0
    assert s["regret"]["dream"] == 1.0 and s["regret"]["dream-expected"] == 10.0
    assert s["regret"]["validation"] == pytest.approx((10 + 0) / 2) and "validation-4" not in s["regret"]
    assert s["snapshots"] == 6 and s["spearman_dream_expected_test"] == pytest.approx(0.0)


def test_vae_seed_band_reports_the_probe_band():
    vs = load_script("vae_seeds")
    rows = [{"seed": k, "psnr": 32.0, "ssim": 0.95, "ae_phase_psnr": None, "step": 900, "last_psnr": 32.0,
             "train_seconds": 60.0, "r2": {"speed": r, "heading_error": 0.1}} for k, r in enumerate((0.96, 0.98, 0.97))]
    s = vs.summarise(rows)
    assert s["r2_mean"]["speed"] == pytest.approx(0.97) and s["r2_std"]["speed"] == pytest.approx(0.01)
    text = vs.table(rows, s, "band")
    assert "| R² speed | R² heading_error |" in text and "| 0.980 | 0.100 |" in text
    assert "speed 0.970 ± 0.010" in text
    assert "r2_mean" not in vs.summarise([{k: v for k, v in r.items() if k != "r2"} for r in rows])


def test_ablation_reuses_a_benchmark_only_on_latents_of_the_same_encoder(tmp_path):
    downstream = load_script("encoder_ablation").downstream
    mine = write_latent_dataset(tmp_path / "mine", [6, 6], encoder={"repo_id": "local/ae", "hash": "a" * 64})
    other = write_latent_dataset(tmp_path / "other", [6, 6], encoder={"repo_id": "local/vaegan", "hash": "b" * 64})
    bench = tmp_path / "bench"
    bench.mkdir()
    (bench / "benchmark.json").write_text(json.dumps({"settings": {"dataset": str(other), "seeds": 3}, "wall_s": 1}))
    with pytest.raises(SystemExit, match="come from encoder bbbbbbbbbbbb, not this variant's aaaaaaaaaaaa"):
        downstream(mine, tmp_path / "unused", "cpu", 3, 1, bench)
    # the same encoder but another number of training seeds: not the row asked for
    (bench / "benchmark.json").write_text(json.dumps({"settings": {"dataset": str(mine), "seeds": 2}, "wall_s": 1}))
    with pytest.raises(SystemExit, match="2 training seeds, not --dt-seeds 3"):
        downstream(mine, tmp_path / "unused", "cpu", 3, 1, bench)
    # the right benchmark whose dt row is unfinished: said so, nothing invented
    (bench / "benchmark.json").write_text(json.dumps({"settings": {"dataset": str(mine), "seeds": 3}, "wall_s": 1}))
    with pytest.raises(SystemExit, match="dt row is not evaluated for every seed"):
        downstream(mine, tmp_path / "unused", "cpu", 3, 1, bench)
    assert not (tmp_path / "unused").exists()
    # finished: the dt row's statistics over every test episode, against the best behaviour row
    for s, returns in enumerate(([100.0, 300.0], [200.0, 400.0], [300.0, 500.0])):
        path = bench / "eval" / "dt" / f"seed{s}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"returns": returns, "seeds": [7, 8], "target_return": 900.0}))
    (bench / "eval" / "behaviour").mkdir()
    (bench / "eval" / "behaviour" / "random.json").write_text(json.dumps({"returns": [400.0, 600.0], "seeds": [7, 8]}))
    row = downstream(mine, tmp_path / "unused", "cpu", 3, 1, bench)
    assert row["mean"] == pytest.approx(300.0) and row["seed_means"] == [200.0, 300.0, 400.0]
    assert row["seed_std"] == pytest.approx(100.0) and row["episodes"] == 6 and row["target"] == 900.0
    assert row["best_behaviour"] == {"name": "random", "mean": 500.0} and row["benchmark"] == str(bench)


def test_compare_benchmarks_pairs_by_training_seed_and_episode(tmp_path, capsys):
    cmp = load_script("compare_benchmarks")

    def bench(name, per_seed):
        d = tmp_path / name / "eval" / "dt"
        d.mkdir(parents=True)
        for s, returns in per_seed.items():
            (d / f"seed{s}.json").write_text(json.dumps({"returns": returns, "seeds": [11, 12],
                                                         "target_return": 700.0 + s}))
        return tmp_path / name

    a = bench("a", {0: [100.0, 200.0], 1: [300.0, 300.0]})
    b = bench("b", {0: [110.0, 230.0], 1: [300.0, 340.0], 2: [0.0, 0.0]})  # seed 2 only in b: not compared
    out = cmp.main([str(a), str(b)])
    assert [s["diff"] for s in out["seeds"]] == [20.0, 20.0] and out["diff"] == 20.0
    assert out["se_over_seeds"] == 0.0 and out["episodes"] == 4
    assert out["se_over_episodes"] == pytest.approx(np.std([10, 30, 0, 40], ddof=1) / 2)
    assert "B − A +20.0 ± 0.0 (SE over 2 training seeds)" in capsys.readouterr().out
    # another evaluation's test seeds are refused, not paired
    (b / "eval" / "dt" / "seed1.json").write_text(json.dumps({"returns": [1.0, 2.0], "seeds": [11, 13]}))
    with pytest.raises(SystemExit, match="different test seeds"):
        cmp.main([str(a), str(b)])
    # latent distance: a set against itself is 0, against other latents it is not
    la = write_latent_dataset(tmp_path / "la", [6, 6], seed=0)
    lb = write_latent_dataset(tmp_path / "lb", [6, 6], seed=1)
    assert cmp.latent_distance(la, la) == {"mean_abs_in_std": 0.0, "max_abs_in_std": 0.0, "relative_l2": 0.0}
    assert cmp.latent_distance(la, lb)["relative_l2"] > 0.1


def test_compare_rollouts_drives_each_policy_on_the_same_track(tmp_path, capsys):
    cr = load_script("compare_rollouts")
    out = tmp_path / "roll.png"
    assert cr.main(["--seed", "3", "--policy", "pursuit:skill=1", "--policy", "random", "--steps", "30", "--every",
                    "10", "--renderer", "fast", "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("pursuit:skill=1: return") and ", 30 steps," in lines[0]
    assert lines[1].startswith("random: return") and out.stat().st_size > 10_000
    # the same seed is the same track: a scripted driver repeats itself exactly
    a, b = cr.rollout("pursuit:skill=1", 3, 30, "fast"), cr.rollout("pursuit:skill=1", 3, 30, "fast")
    assert np.array_equal(a["frames"][0], b["frames"][0]) and np.array_equal(a["actions"], b["actions"])
    with pytest.raises(SystemExit):
        cr.main(["--seed", "3", "--policy", "random", "--out", str(out)])
    # --vae: a row of what a latent policy sees of the first policy's frames (an untrained tiny VAE here)
    from ldt.models.vae import VAEGAN, preset_config

    VAEGAN(preset_config("tiny")).save_pretrained(tmp_path / "vae")
    rec = cr.reconstructions(tmp_path / "vae", a["frames"][:3])
    assert rec.shape == (3, 96, 96, 3) and rec.dtype == np.uint8
    assert cr.main(["--seed", "3", "--policy", "pursuit:skill=1", "--policy", "random", "--steps", "12", "--vae",
                    str(tmp_path / "vae"), "--renderer", "fast", "--out", str(tmp_path / "r2.png")]) == 0
    assert len([x for x in capsys.readouterr().out.splitlines() if ": return" in x]) == 2


def test_track_failures_splits_the_tracks_by_where_the_named_rows_fail(tmp_path, capsys):
    tf = load_script("track_failures")
    out = tmp_path / "study"

    def write(rel, seeds, returns):
        p = out / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps({"seeds": seeds, "returns": returns}))

    seeds = [11, 12, 13, 14]
    write("eval/behaviour/pursuit.json", seeds, [600.0, 600.0, 640.0, 640.0])  # median 620: failures below 310
    write("eval/behaviour/random.json", seeds, [-30.0] * 4)
    write("eval/e303/dt/seed0.json", seeds, [10.0, 700.0, 20.0, 650.0])       # fails on 11 and 13
    write("eval/e303/dt/seed1.json", seeds[::-1], [600.0, 300.0, 700.0, 350.0])  # listed in another order: 13 fails
    write("eval/e303/bc/seed0.json", seeds, [500.0, 100.0, 800.0, 900.0])
    assert tf.main(["--out", str(out), "--rows", "dt", "--compare", "bc"]) == 0
    text = capsys.readouterr().out
    assert "below 310" in text and "hard tracks: 2 of 4" in text  # 13 (2 of 2 fail) and 11 (1 of 2: half)
    rows = {line.split(" | ")[0].strip("| "): line.strip("| ").split(" | ") for line in text.splitlines()
            if line.startswith("| ") and "---" not in line}
    assert rows["dt"][1:] == ["75%", "0%", "170", "662"]  # hard: 10, 350, 20, 300; the rest 700, 700, 650, 600
    assert rows["bc"][1:] == ["0%", "50%", "650", "500"]
    assert rows["pursuit (behaviour)"][1:] == ["0%", "0%", "620", "620"]
    with pytest.raises(SystemExit, match="no eval/e303/iql"):
        tf.main(["--out", str(out), "--rows", "iql"])
    # the behaviour row's second draw of test seeds counts, as in results.md: median of 6 episodes 600, cut 300
    write("eval-more/behaviour/pursuit.json", [15, 16], [100.0, 100.0])
    assert tf.main(["--out", str(out), "--rows", "dt"]) == 0
    assert "below 300" in capsys.readouterr().out


def test_dream_vs_real_regret_is_the_test_return_lost_by_each_choice():
    summarise = load_script("dream_vs_real").summarise
    runs = [{"name": "a", "steps": [1, 2, 3], "dream": [1, 3, 2], "val": [3, 1, 2], "val4": [1, 2, 3],
             "test": [10.0, 30.0, 20.0]},
            {"name": "b", "steps": [1, 2, 3], "dream": [2, 1, 0], "val": [0, 1, 2], "val4": [0, 2, 1],
             "test": [5.0, 6.0, 7.0]}]
    res = summarise(runs)
    # a: the dream picks 30 (the best), validation 10 (20 lost), its first 4 episodes 20 (10 lost); b: the dream
    # picks 5 (2 lost), validation 7 (0), the first 4 episodes 6 (1)
    assert res["regret"] == {"dream": 1.0, "validation": 10.0, "validation-4": 5.5}
    assert res["snapshots"] == 6 and res["runs"] == 2
    # dream (1,3,2,2,1,0) ranks 2.5,6,4.5,4.5,2.5,1; test (10,30,20,5,6,7) ranks 4,6,5,1,2,3: the Pearson of the
    # ranks is 7.5 / sqrt(16.5 x 17.5)
    assert abs(res["spearman_dream_test"] - 7.5 / (16.5 * 17.5) ** 0.5) < 1e-9


def test_study_recheck_counts_training_seed_spread_and_flags_uncounted_cpu(tmp_path):
    """The committed paper-data state read again: the same Δ as its results.md, a wider CI once the training seeds
    are resampled too, and the two train cells whose CPU record misses an attempt."""
    from pathlib import Path

    state = Path(__file__).resolve().parents[1] / "docs" / "results" / "paper_data" / "state"
    out = tmp_path / "recheck.json"
    assert load_script("study_recheck").main([str(state), "--contrast", "dt:bc", "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    rows = {r["name"]: r for r in rep["rows"]}
    assert rep["best"] == "behaviour:pursuit_skill=0.7"
    act = rows["act"]  # paired: [-8.0, +61.4]; ACT's seed spread (754 / 496 / 664 on 30 tracks) widens it
    assert act["estimate"] == pytest.approx(27.8, abs=0.05) and act["test_seeds"] == 80 and act["seeds"] == [3, 1]
    assert act["ci"][0] < -60 and act["ci"][1] > 100
    assert rows["dt:bc"]["estimate"] == pytest.approx(22.2, abs=0.05) and rows["dt:bc"]["ci"][0] < 0
    assert rows["dt-10%"]["ci"][0] > 0  # the filtered DT stays above the best driver with both spreads
    assert np.mean(rows["dt"]["optimism"]) == pytest.approx(150.1, abs=0.05)
    flagged = sorted(r["cell"] for r in rep["cpu"] if r["undercounted"])
    assert flagged == ["train/act/e303/seed0", "train/dt-24k/e303/seed0"]


def test_bench_dream_plays_the_same_policy_in_the_env_and_in_the_dream(tiny_chain, tmp_path, capsys):
    """The tiny chain's DT, 2 real episodes (exact renderer, cut at 30 steps) against 2 dreams of a world model of
    its latents; the ratio is what CPU each side cost (its value is the benchmark's to report, not this test's)."""
    from ldt.cli.main import main

    wm = tmp_path / "wm"
    assert main(["train-world-model", "--dataset", str(tiny_chain.latent), "--out", str(wm), "--preset", "tiny",
                 "--steps", "10", "--threads", "1"]) == 0
    # the tiny chain's episodes are cut at 40 steps (truncated): no termination to score, and the card says why
    assert "| termination AUROC | – (0 held-out episodes terminate) |" in (wm / "README.md").read_text()
    out = tmp_path / "bench.json"
    assert load_script("bench_dream").main(["--policy", str(tiny_chain.dt), "--world-model", str(wm), "--episodes",
                                            "2", "--rounds", "1", "--max-steps", "30", "--json", str(out)]) == 0
    r = json.loads(out.read_text())["rounds"][0]
    assert r["real_mean_length"] == 30 and 1 <= r["dream_mean_length"] <= 30  # the env's cut; a dream may stop first
    assert r["real_cpu_per_episode"] > 0 and r["dream_cpu_per_episode"] > 0
    assert r["episode_ratio"] == pytest.approx(r["real_cpu_per_episode"] / r["dream_cpu_per_episode"])
    assert "real / dream CPU:" in capsys.readouterr().out


def test_conditioning_probe_replays_the_expert_and_shifts_the_returns_as_a_target_would(tiny_chain, tmp_path, capsys):
    import torch

    from ldt.data.transitions import step_columns
    from ldt.data.windows import LatentEpisodes
    from ldt.env.factory import Renderer
    from ldt.policies.latent_policy import load_latent_model

    cp = load_script("conditioning_probe")
    episodes = LatentEpisodes.load(str(tiny_chain.latent))
    rows = np.arange(episodes.num_frames)
    spec = cp.best_scripted({"policies": [{"index": 0, "spec": "pursuit:skill=1"},
                                          {"index": 1, "spec": "pursuit:skill=0.3"}]}, episodes)
    assert spec == "pursuit:skill=1"
    labels = cp.expert_labels(episodes, rows, step_columns(episodes).reward, spec, Renderer.EXACT)
    own = episodes.policy_index == 0
    # pursuit:skill=1 has no noise nor lapses: its replayed intent is what it recorded; skill 0.3's is not
    np.testing.assert_allclose(labels[own], episodes.actions[own], atol=1e-6)
    assert ((labels[~own] - episodes.actions[~own]) ** 2).mean() > 1e-3
    # a target equal to an episode's own return is the data's conditioning; another moves every valid slot alike
    model, _ = load_latent_model(str(tiny_chain.dt))
    first = np.arange(episodes.episode_starts[0], episodes.episode_ends[0])
    ret = float(episodes.returns_to_go[first[0]])
    np.testing.assert_array_equal(cp.conditioned_actions(model, episodes, first, ret),
                                  cp.conditioned_actions(model, episodes, first, None))
    seen = []
    real_act = model.act
    model.act = lambda w: (seen.append(w["returns_to_go"].clone()), real_act(w))[1]
    cp.conditioned_actions(model, episodes, first[-3:], ret + 100.0)
    plain = episodes.windows(first[-3:], int(model.config.window_length), as_torch=True)
    delta = seen[0] - plain["returns_to_go"]
    assert torch.allclose(delta[plain["mask"]], torch.tensor(100.0)) and bool((delta[~plain["mask"]] == 0).all())
    model.act = real_act
    # the script end to end: a row per behaviour policy, the figure and the json
    assert cp.main(["--policy", str(tiny_chain.dt), "--episodes", "2", "--targets", "0,50", "--out",
                    str(tmp_path / "probe")]) == 0
    out = json.loads((tmp_path / "probe" / "probe.json").read_text())
    assert set(out["summary"]) == {"pursuit:skill=1", "pursuit:skill=0.3"} and out["expert"] == spec
    assert out["summary"]["pursuit:skill=1"]["expert_to_recorded"] < 1e-10
    assert (tmp_path / "probe" / "probe.png").stat().st_size > 0 and "| pursuit:skill=0.3 |" in capsys.readouterr().out
