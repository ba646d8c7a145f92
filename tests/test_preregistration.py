"""Issue 37: differences that count training seeds and test tracks (a two-level bootstrap, Holm over the family),
a study's pre-registration (what is confirmatory, on which draw), and the paper-claim study it fixes."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest

from ldt.benchmark.contrasts import contrast, holm_family, replicates
from ldt.benchmark.preregistration import load_preregistration, pin
from ldt.benchmark.prereg_report import registered_lines
from ldt.benchmark.study import EXPERIMENTS, find_study, plan_study
from ldt.benchmark.study_run import _chunks, study_test_seed
from ldt.core.errors import ConfigError, UsageError
from ldt.env.factory import DEFAULT_VAL_SEED, draw_seeds

CLAIM = find_study("paper-claim")


def test_the_two_level_bootstrap_matches_the_hand_computed_distribution():
    # a[i][j] = 4i + 2j (2 training seeds x 2 tracks), b = 1 everywhere: a replicate's mean is 2 S + T - 1 with
    # S = i1 + i2 (the seeds drawn) and T = j1 + j2 (the tracks drawn), each Binomial(2, 1/2) and independent:
    # E = 2, Var = 4 * 0.5 + 0.5 = 2.5, P(Δ <= 0) = P(S = 0, T <= 1) = 1/4 * 3/4 = 3/16
    a, b = [[0.0, 2.0], [4.0, 6.0]], [[1.0, 1.0]]
    draws = replicates(a, b, reps=40_000, seed=1)
    assert abs(draws.mean() - 2.0) < 0.03 and abs(draws.var() - 2.5) < 0.06
    assert abs(np.mean(draws <= 0) - 3 / 16) < 0.01
    c, _ = contrast("a − b", a, b, reps=40_000, seed=1)
    assert c.estimate == 2.0 and abs(c.p - 2 * 3 / 16) < 0.02 and c.seeds == (2, 1) and c.test_seeds == 2
    # resampling the tracks alone (the old paired CI) would see Var(T) = 0.5 only: the seeds' spread is counted
    one_level = np.var([np.mean(np.asarray(a)[:, j]) for j in np.random.default_rng(0).integers(0, 2, (40_000, 2))])
    assert one_level < 0.6 < draws.var()


def test_holm_adjusts_the_family_and_its_intervals_widen_with_the_step():
    rng = np.random.default_rng(0)
    base = rng.normal(500, 80, size=(1, 60))
    strong = base + 200 + rng.normal(0, 5, size=(3, 60))     # far above: p at its floor
    null = np.repeat(base, 3, axis=0)                        # the same returns: every replicate's Δ is 0
    family = holm_family({"strong": (strong, base), "null": (null, base)}, reps=2000)
    s, n = family
    assert s.confirmed and s.p == 1 / 2000 and s.p_holm == pytest.approx(2 / 2000)  # m = 2 at the first step
    assert not n.confirmed and n.p == 1.0 and n.p_holm == 1.0 and n.ci == pytest.approx((0.0, 0.0), abs=1e-9)
    # the first step tests at α/2: its interval is the 97.5% one, wider than the unadjusted 95%
    assert s.ci_holm[0] < s.ci[0] and s.ci_holm[1] > s.ci[1]
    with pytest.raises(ValueError, match="not on the same test seeds"):
        replicates(strong, base[:, :10])


def test_holm_intervals_after_the_step_where_holm_stops_take_that_steps_level():
    from ldt.benchmark.contrasts import _interval

    # Δ = 0.3 on 50 tracks of ±1 around it: each contrast's p ≈ 0.03 < 0.05, but 3 × the smallest > 0.05, so Holm
    # stops at its first step and keeps all three; the later two were never tested at a laxer level, so their
    # intervals are the first step's (1 − α/3) too, and none excludes 0 (y's unadjusted 95% interval does)
    z, b = np.tile([1.0, -1.0], 25)[None, :], np.zeros((1, 50))
    pairs = {"x": (0.3 + z, b), "y": (0.3 + z, b), "w": (0.3 + z, b)}
    family = holm_family(pairs, reps=4000)
    ps = [c.p for c in family]
    assert ps == [0.027, 0.0355, 0.0285]                     # the three bootstrap seeds (0, 1, 2)
    assert all(c.p_holm == pytest.approx(3 * 0.027) and not c.confirmed for c in family)
    for i, c in enumerate(family):
        _, draws = contrast(c.name, *pairs[c.name], reps=4000, seed=i)
        assert c.ci_holm == _interval(draws, 1 - 0.05 / 3) and c.ci_holm[0] < 0
    assert family[1].ci[0] > 0                               # what its rank-3 level (95%) would have said
    # a strong first contrast: Holm rejects it at α/3, then stops at the next (2 × 0.0285 > 0.05): level 1 − α/2
    pairs["x"] = (3.0 + z, b)
    x, y, w = holm_family(pairs, reps=4000)
    assert x.confirmed and x.p_holm == pytest.approx(3 / 4000) and y.p_holm == w.p_holm == pytest.approx(2 * 0.0285)
    for i, c in ((1, y), (2, w)):
        _, draws = contrast(c.name, *pairs[c.name], reps=4000, seed=i)
        assert c.ci_holm == _interval(draws, 1 - 0.05 / 2) and not c.confirmed


def test_a_non_finite_return_is_refused_not_confirmed():
    a, b = np.full((2, 5), 100.0), np.full((1, 5), 50.0)
    a[0, 0] = np.nan  # before: Δ = nan, p = 1 / reps (every comparison with nan is False), "confirmed: < 0"
    with pytest.raises(ValueError, match="1 returns are not finite"):
        contrast("a − b", a, b, reps=200)


def _rows():
    rng = np.random.default_rng(3)
    tracks = draw_seeds(CLAIM.test_seed, 100)

    def row(name, mean, seeds=5):
        return {"name": name, "returns": (mean + rng.normal(0, 60, (seeds, 100))).tolist(),
                "seeds_list": [tracks] * seeds}
    rows = [row("dt", 600), row("bc", 450), row("dt-10%", 700)]   # bc-10% has not run yet
    best = {"name": "pursuit:skill=0.7", "returns": (550 + rng.normal(0, 60, 100)).tolist(), "seeds": tracks}
    return rows, best


def test_results_lead_with_the_registered_contrasts_and_call_the_rest_exploratory(tmp_path):
    reg = load_preregistration(EXPERIMENTS / "paper_claim" / "preregistration.md")
    assert [c[0] for c in reg.contrasts] == ["DT − BC", "DT − best behaviour", "DT-10% − BC-10%"]
    rows, best = _rows()
    standing = pin(tmp_path, reg, cells_done=0)
    assert standing["confirmatory"] and json.loads((tmp_path / "preregistration.json").read_text())["sha256"] == reg.sha256
    text = "\n".join(registered_lines(CLAIM, rows, best, (reg, standing)))
    assert "**confirmatory**" in text and "Every other comparison below is exploratory" in text
    dt_bc = next(line for line in text.splitlines() if line.startswith("| DT − BC (dt − bc)"))
    # a row not yet run: no number, and no verdict for any contrast (Holm is over the whole family)
    assert "| 5 vs 5 | 100 |" in dt_bc and dt_bc.endswith("| – | – | interim |") and "Interim:" in text
    assert "| DT − best behaviour (dt − pursuit:skill=0.7) | 5 vs 1 | 100 |" in text
    assert "| DT-10% − BC-10% | – | – | pending |" in text
    rng = np.random.default_rng(4)
    partial = {"name": "bc-10%", "returns": (690 + rng.normal(0, 60, (3, 100))).tolist(),
               "seeds_list": [draw_seeds(CLAIM.test_seed, 100)] * 3}
    text = "\n".join(registered_lines(CLAIM, [*rows, partial], best, (reg, standing)))
    assert "confirmed" not in text and text.count("| interim |") == 3  # 3 of bc-10%'s 5 seeds: still interim
    full = {**partial, "returns": (690 + rng.normal(0, 60, (5, 100))).tolist(), "seeds_list": partial["seeds_list"] * 2}
    full["seeds_list"] = full["seeds_list"][:5]
    text = "\n".join(registered_lines(CLAIM, [*rows, full], best, (reg, standing)))
    dt_bc = next(line for line in text.splitlines() if line.startswith("| DT − BC (dt − bc)"))
    assert "confirmed: > 0" in dt_bc and "interim" not in text and "pending" not in text

    # the file edited after the first cell ran: the same numbers, every verdict exploratory
    edited = replace(reg, sha256="0" * 64)
    standing = pin(tmp_path, edited, cells_done=0)
    assert not standing["confirmatory"] and "changed after the first cell ran" in standing["why"]
    text = "\n".join(registered_lines(CLAIM, rows, best, (edited, standing)))
    assert "**exploratory**" in text and "confirmed" not in text
    # registered only after cells had run: exploratory too
    late = pin(tmp_path / "late", reg, cells_done=7) if (tmp_path / "late").mkdir() is None else None
    assert not late["confirmatory"] and "after 7 cells had run" in late["why"]


def test_a_preset_that_disagrees_with_its_preregistration_is_one_line(tmp_path):
    src = (EXPERIMENTS / "paper_claim" / "preset.toml").read_text()
    (tmp_path / "preregistration.md").write_text((EXPERIMENTS / "paper_claim" / "preregistration.md").read_text())
    (tmp_path / "preset.toml").write_text(src.replace("test_episodes = 100", "test_episodes = 50"))
    with pytest.raises(ConfigError, match="registers test_episodes = 100, but the study's preset has 50"):
        find_study(str(tmp_path / "preset.toml"))
    (tmp_path / "preset.toml").write_text(src)
    text = (tmp_path / "preregistration.md").read_text()
    (tmp_path / "preregistration.md").write_text(text.replace('a = "dt-10%"', 'a = "dt-5%"'))
    with pytest.raises(ConfigError, match="'dt-5%' is not a row of the study"):
        find_study(str(tmp_path / "preset.toml"))


def test_the_claim_study_tests_on_its_registered_fresh_draw_and_every_snapshot_last(tmp_path):
    assert study_test_seed(CLAIM, 777_000_001) == 2026122201  # the flag's default gives way to the study's draw
    with pytest.raises(UsageError, match="names its own test draw"):
        study_test_seed(CLAIM, 5)
    tracks = set(draw_seeds(CLAIM.test_seed, 100))
    earlier = {s for base in (777_000_001, 777_000_002, DEFAULT_VAL_SEED) for s in draw_seeds(base, 2000)}
    assert len(tracks) == 100 and not tracks & earlier
    facts = {"frames": 303_000, "seeds": list(range(303)), "best_return": 800.0, "behaviour": ["random"]}
    cells = plan_study(tmp_path, CLAIM, facts, tmp_path / "latent", CLAIM.test_seed)
    ids = {c.id: c for c in cells}
    ev = ids["eval/dt/e303/seed4"].argv
    assert ev[ev.index("--episodes") + 1] == "100" and ev[ev.index("--seed") + 1] == "2026122201"
    sel = ids["select/bc/e303/seed0"].argv
    assert sel[sel.index("--episodes") + 1] == "10"
    train = ids["train/bc/e303/seed0"].argv
    assert train[train.index("--steps") + 1] == "24000" and "--precision" not in train
    curve = sorted(c for c in ids if c.startswith("curve/dt/e303/seed0/"))
    assert curve == [f"curve/dt/e303/seed0/step{s}" for s in sorted(["1500", "3000", "6000", "12000", "24000"])]
    snap = ids["curve/dt/e303/seed0/step1500"].argv
    assert snap[snap.index("--policy") + 1].endswith("runs/e303/dt/seed0/snapshots/step-0001500")
    assert snap[snap.index("--episodes") + 1] == "20" and not any(c.startswith("curve/dt-10%") for c in ids)
    # a training seed at a time, the four rows' chains together (2 cores: the short ones fill the core the long
    # one leaves), each with its snapshots' tests: a session that stops keeps whole chains
    # (scripts/study_state.py carries finished chains only)
    rows = ("dt", "bc", "dt-10%", "bc-10%")
    first = {c.id for c in _chunks(CLAIM, cells)[1]}
    assert first == {f"{kind}/{m}/e303/seed0" for kind in ("train", "select", "eval") for m in rows} | {
        "target/dt/e303/seed0", "target/dt-10%/e303/seed0"} | {f"curve/{m}/e303/seed0/step{s}" for m in ("dt", "bc")
                                                               for s in (1500, 3000, 6000, 12000, 24000)}


def test_a_change_of_the_studys_settings_after_the_first_cell_turns_it_exploratory_and_the_data_is_checked(tmp_path):
    from ldt.benchmark.preregistration import check_registered_data

    reg = load_preregistration(EXPERIMENTS / "paper_claim" / "preregistration.md")
    first = CLAIM.settings_sha256
    assert len(first) == 64 and pin(tmp_path, reg, 0, first)["confirmatory"]
    # the same settings written otherwise (a comment, another order of keys, from another folder): the same study
    src = (EXPERIMENTS / "paper_claim" / "preset.toml").read_text()
    (tmp_path / "copy").mkdir()
    shutil.copy(EXPERIMENTS / "paper_claim" / "preregistration.md", tmp_path / "copy" / "preregistration.md")
    (tmp_path / "copy" / "preset.toml").write_text("# a note\n" + src.replace('name = "paper-claim"\n', "")
                                                   .replace("episodes = 303\n", 'episodes = 303\nname = "paper-claim"\n', 1))
    assert find_study(str(tmp_path / "copy" / "preset.toml")).settings_sha256 == first
    assert pin(tmp_path, reg, 0, first)["confirmatory"]
    (tmp_path / "copy" / "preset.toml").write_text(src.replace("seeds = 5", "seeds = 3", 1))  # a row's seeds
    standing = pin(tmp_path, reg, 0, find_study(str(tmp_path / "copy" / "preset.toml")).settings_sha256)
    assert not standing["confirmatory"] and "the study's settings changed after the first cell ran" in standing["why"]
    # a registered data hash: other data is refused in one line naming both
    text = (EXPERIMENTS / "paper_claim" / "preregistration.md").read_text()
    (tmp_path / "p.md").write_text(text.replace("val_episodes = 10\n", f'val_episodes = 10\nlatent_sha256 = "{"a" * 64}"\n'))
    hashed = load_preregistration(tmp_path / "p.md")
    check_registered_data(hashed, "a" * 64)
    with pytest.raises(ConfigError, match="registers latent_sha256 aaaaaaaaaaaa…, but the study's data is bbbbbb"):
        check_registered_data(hashed, "b" * 64)
    (tmp_path / "q.md").write_text(text.replace("val_episodes = 10\n", 'val_episodes = 10\nlatent_sha256 = "9c30"\n'))
    with pytest.raises(ConfigError, match="latent_sha256: expected 64 hex digits"):
        load_preregistration(tmp_path / "q.md")


def test_a_ratio_to_the_best_behaviour_policy_has_the_hand_computed_two_level_distribution():
    from ldt.benchmark.contrasts import ratio, resampled_means

    # a[i][j] = 4i + 2j as above: mean(a*) = 2 S + T; b = [1, 3] on the two tracks: mean(b*) = 1 + T, with the
    # same T (the tracks are drawn once for both rows). ratio* = (2 S + T) / (1 + T): P(ratio* <= 1) = P(S = 0) = 1/4,
    # E = 1.5833 (enumerated over S, T ~ Binomial(2, 1/2)); its 2.5% and 97.5% points sit in the masses at 0 and 4
    a, b = [[0.0, 2.0], [4.0, 6.0]], [[1.0, 3.0]]
    ma, mb = resampled_means(a, b, reps=40_000, seed=1)
    draws = ma / mb
    assert abs(np.mean(draws <= 1) - 0.25) < 0.01 and abs(draws.mean() - 1.5833) < 0.02
    assert ratio(a, b, reps=40_000, seed=1) == (1.5, (0.0, 4.0))
    assert np.array_equal(ma - mb, replicates(a, b, reps=40_000, seed=1))  # the same resampling as a difference
    with pytest.raises(ValueError, match="positive mean"):
        ratio(a, [[-1.0, -3.0]])


def test_results_set_the_papers_table_3_beside_dt_and_bc_with_their_ratios(tmp_path):
    from ldt.benchmark.paper_table import paper_lines
    from ldt.benchmark.statistics import summarise

    assert CLAIM.paper_table == ("dt", "bc", "dt-10%", "bc-10%")
    rows, best = _rows()
    best = {**best, "summary": summarise([best["returns"]])}
    behaviour = [best, {"name": "random", "summary": summarise([[-30.0, -32.0]])}]
    text = "\n".join(paper_lines(CLAIM, rows, behaviour, best, frames=303_000))
    assert "| best behaviour policy | PPO-LSTM 1 (online) | 545.8 ± 127.4 | 1.00 | pursuit:skill=0.7 |" in text
    dt = next(x for x in text.splitlines() if x.startswith("| DT, whole mixture |")).split(" | ")
    assert dt[1:4] == ["Latent Decision Transformer", "433.0 ± 60.5", "0.79"] and dt[4] == "dt"
    a = np.asarray(rows[0]["returns"])
    want = a.mean() / np.mean(best["returns"])
    got, lo, hi = (float(x) for x in dt[6].replace("[", "").replace("]", "").replace(",", "").rstrip(" |").split())
    assert got == pytest.approx(want, abs=0.005) and lo < got < hi and dt[5].endswith("(5 × 100)")
    assert "| BC, whole mixture | Behavioral Cloning | -52.7 ± 13.3 | -0.10 | bc |" in text
    diff = next(x for x in text.splitlines() if x.startswith("| DT − BC |"))
    assert "| +485.7 |" in diff and f"{a.mean() - np.mean(rows[1]['returns']):+.1f} [" in diff
    assert "| filtered data (not in the paper) | – | – | – | dt-10% |" in text
    assert "| filtered data (not in the paper) | – | – | – | bc-10% | pending | – |" in text  # not run yet
    table = [x for x in text.splitlines() if x.startswith("|")]
    assert len(table) == 8 and all(x.count("|") == 8 for x in table), table  # 7 columns on every row
    assert "24,000 × 64 updates (5.1 passes over its 303,000 frames), 5 training seeds, 100 test tracks" in text
    assert "(550." in text or "to -31.0 on this draw" in text


def test_paper_table_names_rows_of_the_study_and_plans_nothing(tmp_path):
    from ldt.benchmark.study import load_study

    text = (EXPERIMENTS / "paper_claim" / "preset.toml").read_text()
    without = tmp_path / "without.toml"
    without.write_text(text.replace('paper_table = ["dt", "bc", "dt-10%", "bc-10%"]\n', ""))
    (tmp_path / "preregistration.md").write_text((EXPERIMENTS / "paper_claim" / "preregistration.md").read_text())
    assert load_study(without).settings_sha256 == CLAIM.settings_sha256 and load_study(without).paper_table == ()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('paper_table = ["dt", "bc",', 'paper_table = ["dt", "bcc",'))
    with pytest.raises(ConfigError, match=r"bad.toml: paper_table: 'bcc' is not a row of the study"):
        load_study(bad)
