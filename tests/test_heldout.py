"""Held-out-view evaluation: view sets in suites (expansion, names, hashes), the jobs'
handling of them, the interpolation / extrapolation scores by hand, and the report's
table and plot (no simulation; made-up test numbers, not benchmark results)."""
import csv
import hashlib
import json
import os

import numpy as np
import pytest
from PIL import Image

from mv_bench.harness import jobs, records

from mv_bench.report import findings, findings_render, heldout, write as report
from mv_bench.harness.suite import SuiteError, count_jobs, expand, load_suite
from mv_bench.robots.placement import MULTIVIEW_YAW_BOUNDS, OOD_YAW_RANGES

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SUITES = os.path.join(ROOT, "configs", "suites")
#: a suite's training block for bc_quick (best-validation weights: no snapshot ensemble)
QUICK_TRAIN = {"config": os.path.join(ROOT, "configs", "bc_quick.json"), "snapshot_ensemble": None}
SPARSE = {"sparse2": [-0.59, 0.20], "sparse3": [-0.59, -0.20, 0.20], "sparse5": [-0.59, -0.39, -0.20, 0.00, 0.20]}
#: sha256 of the sorted (job id, config hash) pairs of each existing suite: a change here
#: means that suite's records no longer count as done, so it changes only with a default
#: changed on purpose; view sets add jobs only, which is what this guards
FROZEN = {"evidence": (276, "173c88db9ba58111"), "paper": (1810, "f0365af81c95cb92"),
          "quick": (20, "5e7b14f54c5a8639"), "smoke": (12, "dca57143f99c1891")}


def _digest(jobs_):
    return hashlib.sha256(json.dumps(sorted((j.id, j.config_hash) for j in jobs_)).encode()).hexdigest()[:16]


# --------------------------------------------------------------------------- suites


@pytest.mark.parametrize("name", sorted(FROZEN))
def test_existing_suites_keep_their_jobs_and_hashes(name):
    found = expand(load_suite(os.path.join(SUITES, f"{name}.json")))
    assert (len(found), _digest(found)) == FROZEN[name]


def test_view_sets_only_add_jobs(tmp_path):
    spec = json.load(open(os.path.join(SUITES, "evidence.json")))
    spec["train"] = {"config": os.path.join(ROOT, "configs", "bc_benchmark.json")}
    path = tmp_path / "s.json"
    path.write_text(json.dumps(spec))
    before = {j.id: j.config_hash for j in expand(load_suite(str(path)))}
    spec["view_sets"] = {"sparse2": SPARSE["sparse2"]}
    path.write_text(json.dumps(spec))
    after = {j.id: j.config_hash for j in expand(load_suite(str(path)))}
    assert {k: after[k] for k in before} == before
    assert all("/sparse2" in k for k in set(after) - set(before))


def test_heldout_suite_expands_to_its_policies_and_conditions():
    suite = load_suite(os.path.join(SUITES, "heldout.json"))
    found = expand(suite)
    # 5 datasets; 5 policies x 3 seeds; each in T_m, T_f and the 12 ranges
    assert count_jobs(found) == {"collect": 5, "train": 15, "eval": 15 * 14}
    assert len({j.id for j in found}) == len(found)
    by_id = {j.id: j for j in found}
    c = by_id["collect/door/sparse3"]
    assert (c.params["view"], c.params["env_view"], c.params["base_yaws"]) == ("sparse3", "multiview", SPARSE["sparse3"])
    assert "env_view" not in by_id["collect/door/multiview"].params
    assert by_id["train/door/sparse5/200demos/seed2"].deps == ["collect/door/sparse5"]
    evals = [j for j in found if j.kind == "eval"]
    assert {j.params["policy"] for j in evals} == {"bc_multiview", "bc_fixed", "bc_sparse2", "bc_sparse3", "bc_sparse5"}
    for name, yaws in SPARSE.items():
        mine = [j for j in evals if j.params["train_view"] == name]
        assert len(mine) == 3 * 14 and {j.params["policy"] for j in mine} == {f"bc_{name}"}
        assert all(j.params["train_yaws"] == yaws and j.params["train_yaw_range"] == [min(yaws), max(yaws)]
                   for j in mine)
        ranges = sorted(tuple(j.params["yaw_range"]) for j in mine if j.params["yaw_range"] is not None)
        assert ranges == sorted(list(OOD_YAW_RANGES) * 3)
        assert {j.params["eval_view"] for j in mine if j.params["yaw_range"] is None} == {"multiview", "fixed"}
    assert all("train_yaws" not in j.params for j in evals if j.params["train_view"] in ("multiview", "fixed"))
    assert {j.params["episodes"] for j in evals if j.params["yaw_range"] is not None} == {10}
    assert {j.params["episodes"] for j in evals if j.params["yaw_range"] is None} == {30}
    # a seed's part (the suite's parts) keeps every job's hash
    part = {j.id: j.config_hash for j in expand(load_suite(os.path.join(SUITES, "heldout.json"), ["seeds=[2]"]))}
    assert part and all(by_id[k].config_hash == v for k, v in part.items())
    assert count_jobs(list(map(by_id.get, part))) == {"collect": 5, "train": 5, "eval": 70}


def test_a_view_sets_members_enter_its_hashes(tmp_path):
    def hashes(yaws):
        path = tmp_path / "s.json"
        path.write_text(json.dumps({"name": "t", "view_sets": {"two": yaws},
                                    "train": QUICK_TRAIN}))
        return {j.id: j.config_hash for j in expand(load_suite(str(path)))}

    a, b = hashes([-0.59, 0.2]), hashes([-0.59, 0.1])
    assert a["collect/door/two"] != b["collect/door/two"] and a["train/door/two/200demos/seed1"] != \
        b["train/door/two/200demos/seed1"]
    assert a["collect/door/multiview"] == b["collect/door/multiview"]


@pytest.mark.parametrize("view_sets, message", [
    ({"Sparse": [0.1]}, "lower-case"), ({"fixed": [0.1]}, "not a view"), ({"a/b": [0.1]}, "lower-case"),
    ({"s": []}, "non-empty list"), ({"s": ["x"]}, "non-empty list"), ({"s": [True]}, "non-empty list"),
    ({"s": 0.2}, "non-empty list"), ([[0.1]], "must be an object")])
def test_bad_view_sets_are_one_line_errors(tmp_path, view_sets, message):
    path = tmp_path / "s.json"
    path.write_text(json.dumps({"name": "t", "view_sets": view_sets,
                                "train": QUICK_TRAIN}))
    with pytest.raises(SuiteError, match=message):
        load_suite(str(path))


# --------------------------------------------------------------------------- jobs


def _suite_jobs(tmp_path):
    path = tmp_path / "s.json"
    path.write_text(json.dumps({"name": "t", "view_sets": {"sparse2": SPARSE["sparse2"]}, "demo_counts": [4],
                                "ood": {"demos": 4, "yaw_ranges": [[-0.8, -0.7]]},
                                "train": QUICK_TRAIN}))
    return {j.id: j for j in expand(load_suite(str(path)))}


def test_a_view_sets_collection_uses_the_multiview_task_at_its_yaws(tmp_path, monkeypatch):
    import mv_bench.data.collect as collect_module

    seen = {}

    def fake_collect(task, view, episodes, out, **kwargs):
        seen.update(task=task, view=view, out=out, **kwargs)
        return collect_module.CollectReport(demos=episodes, attempts=episodes, failures=0, steps=1, seconds=1.0)

    monkeypatch.setattr(collect_module, "collect", fake_collect)
    monkeypatch.setattr("mv_bench.data.dataset.episode_digests", lambda path: [])  # fake_collect writes no file
    paths = jobs.Paths(suite="t", work=str(tmp_path / "w"), results=str(tmp_path / "r"))
    fields = jobs.run_collect(_suite_jobs(tmp_path)["collect/door/sparse2"], paths, resume=False, progress=False)
    assert seen["view"] == "multiview" and seen["env_kwargs"] == {"base_yaws": (-0.59, 0.2)}
    assert seen["out"].endswith(os.path.join("data", "door_sparse2.hdf5"))
    assert fields["view"] == "sparse2" and fields["base_yaws"] == [-0.59, 0.2]
    jobs.run_collect(_suite_jobs(tmp_path)["collect/door/fixed"], paths, resume=False, progress=False)
    assert seen["view"] == "fixed" and seen["env_kwargs"] is None


def test_a_view_sets_eval_record_names_its_training_yaws(tmp_path, monkeypatch):
    seen = {}

    def fake_condition(factory, task, eval_view, yaw_range, *args, **kwargs):
        seen.update(eval_view=eval_view, yaw_range=yaw_range)
        return {"episodes": 2, "successes": 1}

    monkeypatch.setattr(jobs, "evaluate_condition", fake_condition)
    paths = jobs.Paths(suite="t", work=str(tmp_path / "w"), results=str(tmp_path / "r"))
    job = _suite_jobs(tmp_path)["eval/door/sparse2/4demos/seed1/yaw-0.80_-0.70"]
    ckpt = paths.checkpoint("door", "sparse2", 4, 1)
    os.makedirs(os.path.dirname(ckpt))
    open(ckpt, "w").close()
    fields = jobs.run_eval(job, paths, progress=False)
    assert fields["policy"] == "bc_sparse2" and fields["train_view"] == "sparse2"
    assert fields["train_yaws"] == [-0.59, 0.2] and fields["train_yaw_range"] == [-0.59, 0.2]
    assert seen == {"eval_view": "multiview", "yaw_range": [-0.8, -0.7]}


# --------------------------------------------------------------------------- scores

#: successes of 10 per range (the paper's 12 ranges, in order) and seed
SEED_SUCCESSES = {1: [0, 1, 5, 4, 3, 2, 6, 7, 8, 9, 2, 0], 2: [1, 1, 7, 6, 5, 4, 8, 9, 9, 10, 3, 1]}
#: a third seed with only the four extrapolation ranges ([-0.8, -0.7], [-0.7, -0.6], [0.2, 0.3], [0.3, 0.4])
SEED3 = {0: 0, 1: 2, 10: 1, 11: 1}


def test_ranges_are_classified_by_their_midpoint_against_the_hull():
    sparse2 = {"yaws": SPARSE["sparse2"]}
    classes = [heldout.classify(lo, hi, sparse2) for lo, hi in OOD_YAW_RANGES]
    assert classes == ["extrapolation"] * 2 + ["interpolation"] * 8 + ["extrapolation"] * 2
    # a sparser or denser set with the same ends, and pi_m's arc, score the same ranges
    for train in ({"yaws": SPARSE["sparse5"]}, {"range": tuple(MULTIVIEW_YAW_BOUNDS)}):
        assert [heldout.classify(lo, hi, train) for lo, hi in OOD_YAW_RANGES] == classes
    assert {heldout.classify(lo, hi, {"yaws": [0.0]}) for lo, hi in OOD_YAW_RANGES} == {"extrapolation"}
    assert heldout.classify(-0.1, 0.1, {"yaws": [0.0]}) == "extrapolation"  # one yaw: nothing lies between
    assert heldout.classify(0.15, 0.25, sparse2) == "interpolation"  # midpoint on the hull's end: inside
    assert heldout.classify(0.15, 0.2500001, sparse2) == "interpolation"  # within the tolerance
    assert heldout.classify(0.15, 0.26, sparse2) == "extrapolation"


def _curve(train_yaws=None, train_yaw_range=None, with_seed3=False):
    points = []
    for k, (lo, hi) in enumerate(OOD_YAW_RANGES):
        by_seed = {s: n[k] / 10 for s, n in SEED_SUCCESSES.items()}
        if with_seed3 and k in SEED3:
            by_seed[3] = SEED3[k] / 10
        points.append({"lo": lo, "hi": hi, "by_seed": by_seed, "mean": float(np.mean(list(by_seed.values()))),
                       "band": None, "seeds": len(by_seed), "episodes": 10 * len(by_seed)})
    return {"points": points, "train_yaws": [tuple(train_yaws)] if train_yaws else [],
            "train_yaw_ranges": [tuple(train_yaw_range)] if train_yaw_range else [], "seeds": 3 if with_seed3 else 2}


def test_interpolation_and_extrapolation_scores_by_hand():
    s = heldout.scores(_curve(train_yaws=SPARSE["sparse2"], with_seed3=True))
    # interpolation, ranges 3-10 ([-0.6, -0.5] .. [0.1, 0.2]): seed 1 44/80, seed 2 58/80; seed 3 lacks them
    assert s["interpolation"] == pytest.approx((0.55 + 0.725) / 2)
    assert s["interpolation_2se"] == pytest.approx(0.175)  # two seeds: 2 SE = |a - b|
    assert (s["interpolation_ranges"], s["interpolation_seeds"]) == (8, 2)
    # extrapolation, the other four: seed 1 3/40, seed 2 6/40, seed 3 4/40
    per_seed = [0.075, 0.15, 0.1]
    assert s["extrapolation"] == pytest.approx(0.325 / 3)
    assert s["extrapolation_2se"] == pytest.approx(2 * np.std(per_seed, ddof=1) / np.sqrt(3))
    assert s["extrapolation_2se"] == pytest.approx(0.0440959, abs=1e-6)
    assert (s["extrapolation_ranges"], s["extrapolation_seeds"]) == (4, 3)
    # pi_f: trained at 0 only, nothing between: interpolation n/a, every range extrapolation
    f = heldout.scores(_curve(train_yaw_range=[0.0, 0.0]))
    assert f["interpolation"] is None and f["interpolation_2se"] is None and f["interpolation_ranges"] == 0
    assert f["extrapolation"] == pytest.approx((47 / 120 + 64 / 120) / 2)
    assert f["extrapolation_2se"] == pytest.approx(17 / 120)
    # pi_m's arc scores the same ranges as sparse2
    m = heldout.scores(_curve(train_yaw_range=MULTIVIEW_YAW_BOUNDS))
    assert m["interpolation"] == pytest.approx(0.6375) and m["extrapolation"] == pytest.approx(0.1125)
    # an outside policy (no training yaws): no scores
    assert heldout.scores(_curve())["extrapolation"] is None
    # one seed: a mean, no SE
    one = _curve(train_yaws=SPARSE["sparse2"])
    for p in one["points"]:
        p["by_seed"] = {1: p["by_seed"][1]}
    assert heldout.scores(one)["interpolation"] == pytest.approx(0.55)
    assert heldout.scores(one)["interpolation_2se"] is None


def test_wider_ranges_weigh_more():
    curve = {"points": [{"lo": -0.6, "hi": -0.2, "by_seed": {1: 1.0}}, {"lo": -0.2, "hi": -0.1, "by_seed": {1: 0.0}}],
             "train_yaws": [(-0.59, 0.2)], "train_yaw_ranges": []}
    assert heldout.scores(curve)["interpolation"] == pytest.approx(0.4 / 0.5)


def _question_curves(set_interp_seeds=()):
    """π_m (the arc) and sparse2 on the same per-seed rates; sparse2 gets 0 successes in
    the interpolation ranges for the seeds ``set_interp_seeds``, and a third seed."""
    s = _curve(train_yaws=SPARSE["sparse2"], with_seed3=True)
    for k, p in enumerate(s["points"]):
        for seed in set_interp_seeds:
            if 2 <= k <= 9:
                p["by_seed"][seed] = 0.0
        p["episodes_by_seed"] = {seed: 10 for seed in p["by_seed"]}
    return {("t", "door", "bc_multiview", "multiview", 200): _curve(train_yaw_range=MULTIVIEW_YAW_BOUNDS),
            ("t", "door", "bc_sparse2", "sparse2", 200): s}


def test_the_held_out_questions_pair_each_set_with_pi_m_by_seed():
    h1, h2 = heldout.questions(_question_curves(set_interp_seeds=(1, 2)))
    assert (h1.key, h2.key, h1.source) == ("H1", "H2", findings.QUESTION)
    (p1,), (p2,) = h1.parts, h2.parts
    # between: pi_m's seeds score 44/80 and 58/80, the set's 0 and 0
    assert p1.label == "Door: sparse2" and p1.demos == 200 and p1.seeds == [1, 2]
    assert p1.values == pytest.approx([-0.55, -0.725]) and p1.episodes == [80, 80]
    assert p1.mean == pytest.approx(-0.6375) and p1.hi == pytest.approx(-0.6375 + 0.175)
    assert p1.verdict == findings.NOT_REPRODUCED and h1.verdict == findings.NOT_REPRODUCED
    assert any(n.startswith("8 ranges: [-0.60, -0.50]") for n in p1.notes)
    # beyond: the same rates, so 0 in both seeds; the set's third seed has no pi_m partner
    assert p2.seeds == [1, 2] and p2.values == pytest.approx([0.0, 0.0]) and p2.episodes == [40, 40]
    assert p2.verdict == findings.REPRODUCED
    assert "seed 3: only S has every range; left out" in p2.notes
    # rendered as a question: its words, its combination of parts (two sets here)
    curves = _question_curves(set_interp_seeds=(1, 2))
    curves[("t", "door", "bc_sparse3", "sparse3", 200)] = curves[("t", "door", "bc_sparse2", "sparse2", 200)]
    md = findings_render.markdown([findings.SuiteFindings("t", heldout.questions(curves), 0)])
    assert "### H1: between the training views, a view set loses at most δ to π_m: **does not hold**" in md
    assert "- The finding: no data if no part has data; does not hold if any part does not hold; holds if" in md
    assert "reproduced" not in md
    # one seed lower only: the interval straddles -delta
    (p1,), _ = (f.parts for f in heldout.questions(_question_curves(set_interp_seeds=(1,))))
    assert p1.values == pytest.approx([-0.55, 0.0]) and p1.verdict == findings.INCONCLUSIVE


def test_the_held_out_questions_need_a_view_set_and_pi_m():
    curves = _question_curves()
    assert heldout.questions({k: c for k, c in curves.items() if k[2] == "bc_multiview"}) == []
    h1, _ = heldout.questions({k: c for k, c in curves.items() if k[2] == "bc_sparse2"})
    assert h1.verdict == findings.NO_DATA and "no demo count with OOD records" in h1.parts[0].notes[0]


# --------------------------------------------------------------------------- report


def _write_eval(runs, job, successes, **fields):
    record = records.make_record(
        "eval", "t", job, "door", "test", 1.0, policy_source="test", env_seed=100, episodes=10, successes=successes,
        success_rate=successes / 10, episode_success=[k < successes for k in range(10)], episode_returns=[0.0] * 10,
        episode_steps=[10] * 10, episode_base_yaw=[0.0] * 10, mean_base_yaw=0.0, videos={}, demos=200, **fields)
    records.write_record(records.record_path(runs, "t", job), record)


def test_report_scores_and_plots_view_set_policies(tmp_path):
    runs, out = str(tmp_path / "runs"), str(tmp_path / "out")
    policies = {"multiview": {"train_yaw_range": list(MULTIVIEW_YAW_BOUNDS)}, "fixed": {"train_yaw_range": [0.0, 0.0]},
                "sparse2": {"train_yaw_range": [-0.59, 0.2], "train_yaws": SPARSE["sparse2"]}}
    for view, extra in policies.items():
        for seed, successes in SEED_SUCCESSES.items():
            for k, (lo, hi) in enumerate(OOD_YAW_RANGES):
                _write_eval(runs, f"eval/door/{view}/200demos/seed{seed}/yaw{lo:+.2f}_{hi:+.2f}", successes[k],
                            policy=f"bc_{view}", train_view=view, seed=seed, eval_view="multiview",
                            yaw_range=[lo, hi], **extra)
            _write_eval(runs, f"eval/door/{view}/200demos/seed{seed}/multiview", 5, policy=f"bc_{view}",
                        train_view=view, seed=seed, eval_view="multiview", yaw_range=None, **extra)
    result = report.write_report(runs, out)
    rows = {w["policy"]: w for w in result["robustness"]}
    assert rows["bc_sparse2"]["interpolation"] == pytest.approx(0.6375)
    assert rows["bc_sparse2"]["extrapolation_2se"] == pytest.approx(0.075)
    assert rows["bc_sparse2"]["training_yaws"] == "{-0.59, +0.20}"
    assert rows["bc_fixed"]["interpolation"] is None and rows["bc_fixed"]["training_yaws"] == "{+0.00}"
    assert rows["bc_multiview"]["training_yaws"] == "[-0.59, +0.20]"
    sparse2 = rows["bc_sparse2"]
    cells = f"| {sparse2['interpolation']:.2f} ± {sparse2['interpolation_2se']:.2f} | " \
            f"{sparse2['extrapolation']:.2f} ± {sparse2['extrapolation_2se']:.2f} |"
    assert "| door | bc_sparse2 | 200 | 0.46 | 12 |" in result["leaderboard_md"] and cells in result["leaderboard_md"]
    assert f"| n/a | 0.46 ± {17 / 120:.2f} |" in result["leaderboard_md"]  # π_f
    with open(result["robustness_csv"], newline="") as f:
        back = {w["policy"]: w for w in csv.DictReader(f)}
    assert float(back["bc_sparse2"]["interpolation"]) == pytest.approx(0.6375) and back["bc_fixed"]["interpolation"] == ""
    plot = os.path.join(out, "plots", "t-door-heldout-200demos.png")
    assert plot in result["plots"] and os.path.getsize(plot) > 0
    with Image.open(plot) as im:
        assert im.size[0] > 400 and len(np.unique(np.asarray(im.convert("L")))) > 10
    with open(result["index_html"], encoding="utf-8") as f:
        assert "plots/t-door-heldout-200demos.png" in f.read()
    # the paper's findings read π_m and π_f only; the held-out questions follow them
    (suite,) = result["findings"]
    assert [f.key for f in suite.findings] == ["F1", "F2", "F3", "F4", "H1", "H2"]
    with open(result["findings_md"], encoding="utf-8") as f:
        md = f.read()
    # every policy has the same rates, so the set loses nothing: both questions hold
    assert "### H1: between the training views, a view set loses at most δ to π_m: **holds**" in md
    assert "### H2: beyond the training views, a view set loses at most δ to π_m: **holds**" in md
    assert "Question: a policy trained at a few base yaws" in md and "Paper: the benefits" in md
    h1 = md[md.index("### H1"):md.index("### H2")]
    assert "- Rule (bounded loss): holds if mean − 2 SE > −δ = −0.10" in h1 and "does not hold if mean + 2 SE" in h1
    assert "reproduced" not in h1
    assert "reproduced if mean − 2 SE > −δ" in md[md.index("### F2"):md.index("### F3")]
    with open(result["index_html"], encoding="utf-8") as f:
        assert '<span class="verdict v-reproduced">holds</span>' in f.read()
