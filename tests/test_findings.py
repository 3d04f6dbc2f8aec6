"""The paper's findings in mv-bench report, on synthetic eval records (made-up numbers,
not benchmark results): the statistics, each rule's verdicts, the pairing of episodes,
and findings.md / index.html from one model."""
import argparse
import html.parser
import os

import numpy as np
import pytest

from mv_bench.report import findings as FD
from mv_bench.report import findings_render as FR
from mv_bench.harness import records
from mv_bench.report import write as report
from mv_bench.robots.placement import MULTIVIEW_YAW_BOUNDS, OOD_YAW_RANGES

SUITE = "synthetic"
SEEDS = (1, 2, 3)
DEMOS = 200


def _eval(task, view, seed, eval_view, successes, episodes=10, yaw_range=None, demos=DEMOS, env_seed=100,
          suite=SUITE, base_yaw=None):
    """One eval record of the suite's BC policy trained in ``view``: its first
    ``successes`` episodes succeed. Episode k's base yaw is a function of k (and of the
    condition), the same for every policy, as the same env seed gives."""
    cond = eval_view if yaw_range is None else f"yaw{yaw_range[0]:+.2f}_{yaw_range[1]:+.2f}"
    job = f"eval/{task}/{view}/{demos}demos/seed{seed}/{cond}"
    if base_yaw is None:
        lo, hi = yaw_range if yaw_range is not None else (MULTIVIEW_YAW_BOUNDS if eval_view == "multiview" else (0, 0))
        base_yaw = [lo + (hi - lo) * ((k * 0.37) % 1.0) for k in range(episodes)]
    success = [k < successes for k in range(episodes)]
    return records.make_record(
        "eval", suite, job, task, "test", 1.0, policy=f"bc_{view}", policy_source="test", train_view=view,
        train_yaw_range=list(MULTIVIEW_YAW_BOUNDS) if view == "multiview" else [0.0, 0.0], demos=demos, seed=seed,
        eval_view=eval_view, yaw_range=None if yaw_range is None else list(yaw_range), env_seed=env_seed,
        lanes=8, episodes=episodes, successes=successes, success_rate=successes / episodes, episode_success=success,
        episode_returns=[0.0] * episodes, episode_steps=[10] * episodes, episode_base_yaw=base_yaw,
        mean_base_yaw=float(np.mean(base_yaw)), videos={})


def _view_records(task, eval_view, m, f, episodes=10):
    """π_m and π_f of seeds 1..n in one view: ``m[i]``, ``f[i]`` successes of ``episodes``."""
    return ([_eval(task, "multiview", s, eval_view, k, episodes) for s, k in zip(SEEDS, m)]
            + [_eval(task, "fixed", s, eval_view, k, episodes) for s, k in zip(SEEDS, f)])


def _is(y, group):
    return any(abs(y[0] - a) < 1e-9 and abs(y[1] - b) < 1e-9 for a, b in group)


NEAR = [(-0.1, 0.0), (0.0, 0.1)]
FAR = [(-0.8, -0.7), (-0.7, -0.6), (-0.6, -0.5)]


def _ood_records(task, near_f, far_f, near_m, train_m, other=5):
    """The paper's 12-range sweep (10 episodes each): π_f with ``near_f[i]`` successes in
    the near ranges and ``far_f[i]`` in the far ones, π_m with ``near_m[i]`` near and
    ``train_m[i]`` in its other in-training ranges; every other range ``other``."""
    out = []
    for lo, hi in OOD_YAW_RANGES:
        y = (lo, hi)
        mid = (lo + hi) / 2
        in_training = MULTIVIEW_YAW_BOUNDS[0] <= mid <= MULTIVIEW_YAW_BOUNDS[1]
        for i, seed in enumerate(SEEDS):
            kf = near_f[i] if _is(y, NEAR) else far_f[i] if _is(y, FAR) else other
            km = near_m[i] if _is(y, NEAR) else train_m[i] if in_training else other
            out.append(_eval(task, "fixed", seed, "multiview", kf, yaw_range=y))
            out.append(_eval(task, "multiview", seed, "multiview", km, yaw_range=y))
    return out


def scenario(kind):
    """A whole suite's records whose findings all come out ``kind``."""
    recs = []
    if kind == FD.REPRODUCED:
        recs += _view_records("door", "multiview", [7, 9, 8], [5, 5, 5])  # d = 0.2, 0.4, 0.3
        recs += _view_records("pick_and_insert", "multiview", [6, 7, 8], [1, 2, 2])  # 0.5, 0.5, 0.6
        for task in FD.F2_TASKS:
            recs += _view_records(task, "fixed", [9, 9, 10], [9, 9, 9])  # 0, 0, 0.1
        recs += _view_records("lift", "multiview", [16, 17, 16], [16, 16, 16], episodes=20)  # 0, 0.05, 0
        for task in FD.F3_TASKS:
            recs += _ood_records(task, near_f=[8, 9, 7], far_f=[0, 1, 0], near_m=[8, 8, 9], train_m=[8, 8, 9])
    elif kind == FD.NOT_REPRODUCED:
        recs += _view_records("door", "multiview", [5, 6, 5], [5, 6, 5])  # 0, 0, 0
        recs += _view_records("pick_and_insert", "multiview", [2, 1, 2], [2, 2, 2])  # 0, -0.1, 0
        for task in FD.F2_TASKS:
            recs += _view_records(task, "fixed", [5, 5, 4], [9, 9, 9])  # -0.4, -0.4, -0.5
        recs += _view_records("lift", "multiview", [9, 9, 9], [3, 3, 3])  # 0.6
        for task in FD.F3_TASKS:
            recs += _ood_records(task, near_f=[3, 3, 3], far_f=[3, 3, 3], near_m=[9, 9, 9], train_m=[2, 2, 2])
    else:
        recs += _view_records("door", "multiview", [8, 4, 9], [5, 5, 5])  # 0.3, -0.1, 0.4
        recs += _view_records("pick_and_insert", "multiview", [8, 4, 9], [5, 5, 5])
        for task in FD.F2_TASKS:
            recs += _view_records(task, "fixed", [7, 10, 9], [9, 9, 9])  # -0.2, 0.1, 0
        recs += _view_records("lift", "multiview", [17, 19, 18], [16, 16, 16], episodes=20)  # 0.05, 0.15, 0.1
        for task in FD.F3_TASKS:
            recs += _ood_records(task, near_f=[8, 4, 9], far_f=[5, 5, 5], near_m=[9, 9, 9], train_m=[7, 10, 9])
    return recs


def _suite(recs):
    model = FD.findings(recs)
    assert len(model) == 1 and model[0].suite == SUITE
    return {f.key: f for f in model[0].findings}


def _part(finding, label):
    found = [p for p in finding.parts if p.label == label]
    assert len(found) == 1, [p.label for p in finding.parts]
    return found[0]


# --------------------------------------------------------------------------- statistics and rules


def test_mean_and_standard_error_by_hand():
    mean, se = FD.mean_se([0.2, 0.4, 0.3])
    # sd = sqrt((0.01 + 0.01 + 0) / 2) = 0.1; SE = 0.1 / sqrt(3) = 0.05774
    assert mean == pytest.approx(0.3) and se == pytest.approx(0.1 / np.sqrt(3)) and se == pytest.approx(0.0577, abs=1e-4)
    assert FD.interval(mean, se) == pytest.approx((0.3 - 0.11547, 0.3 + 0.11547), abs=1e-5)
    assert FD.mean_se([0.5]) == (0.5, None) and FD.interval(0.5, None) == (None, None)
    assert FD.mean_se([]) == (None, None)


@pytest.mark.parametrize("rule,values,verdict", [
    # superiority (F1, F3 π_f): δ = 0.1
    (FD.SUPERIORITY, [0.2, 0.4, 0.3], FD.REPRODUCED),  # [0.185, 0.415]
    (FD.SUPERIORITY, [0.3, 0.3, 0.3], FD.REPRODUCED),  # SE 0
    (FD.SUPERIORITY, [0.0, 0.02, -0.01], FD.NOT_REPRODUCED),  # hi 0.021 < δ
    (FD.SUPERIORITY, [-0.3, -0.2, -0.4], FD.NOT_REPRODUCED),  # the other way
    (FD.SUPERIORITY, [0.05, 0.06, 0.04], FD.NOT_REPRODUCED),  # positive, but all of it below δ: checked first
    (FD.SUPERIORITY, [0.3, -0.1, 0.4], FD.INCONCLUSIVE),  # [-0.106, 0.506]
    (FD.SUPERIORITY, [0.2] * 9 + [0.0], FD.INCONCLUSIVE),  # [0.14, 0.22] but one seed is not > 0
    (FD.SUPERIORITY, [0.9], FD.INCONCLUSIVE),  # one seed
    # bounded loss (F2, F3 π_m): loses less than δ?
    (FD.BOUNDED_LOSS, [-0.02, 0.0, 0.02], FD.REPRODUCED),
    (FD.BOUNDED_LOSS, [0.5, 0.6, 0.4], FD.REPRODUCED),  # better is fine: not a claim of equality
    (FD.BOUNDED_LOSS, [-0.3, -0.25, -0.35], FD.NOT_REPRODUCED),  # hi -0.242 < -δ
    (FD.BOUNDED_LOSS, [-0.2, 0.1, 0.0], FD.INCONCLUSIVE),  # [-0.21, 0.14]
    (FD.BOUNDED_LOSS, [0.0], FD.INCONCLUSIVE),
    # equivalence (F4): the whole interval within ±δ
    (FD.EQUIVALENCE, [0.02, -0.02, 0.0], FD.REPRODUCED),
    (FD.EQUIVALENCE, [0.3, 0.35, 0.25], FD.NOT_REPRODUCED),  # lo 0.242 > δ
    (FD.EQUIVALENCE, [-0.3, -0.35, -0.25], FD.NOT_REPRODUCED),
    (FD.EQUIVALENCE, [0.05, 0.15, 0.1], FD.INCONCLUSIVE),  # [0.042, 0.158]
    (FD.EQUIVALENCE, [0.0, 0.0], FD.REPRODUCED),
    (FD.EQUIVALENCE, [0.0], FD.INCONCLUSIVE),
])
def test_rule_verdicts(rule, values, verdict):
    assert rule.verdict(values) == verdict


def test_combining_parts():
    R, N, I, D = FD.REPRODUCED, FD.NOT_REPRODUCED, FD.INCONCLUSIVE, FD.NO_DATA
    assert FD.combine([R, R]) == R
    assert FD.combine([R, N]) == N and FD.combine([D, N]) == N
    assert FD.combine([R, I]) == I and FD.combine([R, D]) == I  # a part without data: at best inconclusive
    assert FD.combine([D, D]) == D and FD.combine([]) == D


# --------------------------------------------------------------------------- pairing


def test_the_paired_difference_uses_the_same_episodes():
    m = _eval("door", "multiview", 1, "multiview", 7)
    f = _eval("door", "fixed", 1, "multiview", 5)
    assert FD.paired_difference(m, f) == (pytest.approx(0.2), 10, None)
    # another env seed: other initial conditions
    diff, n, problem = FD.paired_difference(m, _eval("door", "fixed", 1, "multiview", 5, env_seed=7))
    assert diff is None and "env seeds differ" in problem
    # same env seed but other base yaws (e.g. a record from code that places the base otherwise)
    moved = _eval("door", "fixed", 1, "multiview", 5, base_yaw=[0.01 * k for k in range(10)])
    diff, n, problem = FD.paired_difference(m, moved)
    assert diff is None and "base yaws differ" in problem
    # fewer episodes: the common first ones; episode k of both is the same scene
    short = _eval("door", "fixed", 1, "multiview", 5, episodes=8, base_yaw=m["episode_base_yaw"][:8])
    assert FD.paired_difference(m, short) == (pytest.approx(7 / 8 - 5 / 8), 8, None)


def test_unpaired_seeds_are_left_out_and_named():
    recs = _view_records("door", "multiview", [7, 9, 8], [5, 5, 5])
    recs = [r for r in recs if not (r["policy"] == "bc_fixed" and r["seed"] == 3)]  # π_f seed 3 missing
    recs.append(_eval("door", "fixed", 3, "multiview", 5, suite="other"))  # another suite's: not paired with ours
    model = FD.findings(recs)
    assert [sf.suite for sf in model] == ["other", SUITE]
    part = _part({f.key: f for f in model[1].findings}["F1"], "Door")
    assert part.seeds == [1, 2] and part.values == pytest.approx([0.2, 0.4])
    assert any("seed 3: only π_m" in n for n in part.notes)
    recs = _view_records("door", "multiview", [7, 9, 8], [5, 5, 5])
    recs[4] = _eval("door", "fixed", 2, "multiview", 5, env_seed=101)  # π_f seed 2 on other scenes
    part = _part(_suite(recs)["F1"], "Door")
    assert part.seeds == [1, 3] and any("seed 2: env seeds differ" in n for n in part.notes)


def test_the_largest_demo_count_with_both_policies():
    recs = _view_records("door", "multiview", [7, 9, 8], [5, 5, 5])
    recs += [_eval("door", "multiview", s, "multiview", 1, demos=400) for s in SEEDS]  # π_f has no 400
    recs += [_eval("door", "multiview", s, "multiview", 0, demos=25) for s in SEEDS]
    recs += [_eval("door", "fixed", s, "multiview", 9, demos=25) for s in SEEDS]
    part = _part(_suite(recs)["F1"], "Door")
    assert part.demos == DEMOS and part.values == pytest.approx([0.2, 0.4, 0.3])


def _close(got, want):
    return len(got) == len(want) and np.allclose(np.asarray(got, float), np.asarray(want, float))


def test_yaw_groups_of_the_paper_sweep():
    g = FD.yaw_groups(OOD_YAW_RANGES, MULTIVIEW_YAW_BOUNDS)
    assert _close(g["near"], NEAR) and _close(g["far"], FAR)
    assert _close(g["in_training"], [(-0.6, -0.5), (-0.5, -0.4), (-0.4, -0.3), (-0.3, -0.2), (-0.2, -0.1), (0.1, 0.2)])
    quick = FD.yaw_groups([(-0.8, -0.6), (-0.6, -0.4), (-0.4, -0.2), (-0.2, 0.0), (0.0, 0.2), (0.2, 0.4)],
                          MULTIVIEW_YAW_BOUNDS)
    assert _close(quick["near"], [(-0.2, 0.0), (0.0, 0.2)]) and _close(quick["far"], [(-0.8, -0.6), (-0.6, -0.4)])
    assert _close(quick["in_training"], [(-0.6, -0.4), (-0.4, -0.2)])
    assert "in_training" not in FD.yaw_groups(OOD_YAW_RANGES)


# --------------------------------------------------------------------------- each finding, each verdict


@pytest.mark.parametrize("kind", [FD.REPRODUCED, FD.NOT_REPRODUCED, FD.INCONCLUSIVE])
def test_every_finding_gives_each_verdict(kind):
    found = _suite(scenario(kind))
    assert {k: f.verdict for k, f in found.items()} == {k: kind for k in ("F1", "F2", "F3", "F4")}
    for f in found.values():
        assert all(p.verdict == kind for p in f.parts), [(p.label, p.verdict, p.values) for p in f.parts]


def test_the_numbers_behind_the_verdicts():
    found = _suite(scenario(FD.REPRODUCED))
    door = _part(found["F1"], "Door")
    assert door.seeds == [1, 2, 3] and door.values == pytest.approx([0.2, 0.4, 0.3]) and door.episodes == [10] * 3
    assert door.mean == pytest.approx(0.3) and door.se == pytest.approx(0.0577, abs=1e-4)
    assert (door.lo, door.hi) == pytest.approx((0.1845, 0.4155), abs=1e-4) and door.demos == DEMOS
    lift = _part(found["F4"], "Lift")
    assert lift.values == pytest.approx([0.0, 0.05, 0.0]) and lift.episodes == [20] * 3
    drop = _part(found["F3"], "Door: π_f falls off")
    # near = mean of the two near ranges, far = mean of the three far ones, per seed
    assert drop.values == pytest.approx([0.8, 0.8, 0.7]) and drop.episodes == [50] * 3
    hold = _part(found["F3"], "Door: π_m holds")
    assert hold.values == pytest.approx([0.0, 0.0, 0.0]) and hold.episodes == [80] * 3  # 6 in training + 2 near
    bad = _part(_suite(scenario(FD.NOT_REPRODUCED))["F3"], "PickAndInsert: π_m holds")
    assert bad.values == pytest.approx([-0.7] * 3)


def test_missing_tasks_and_policies_are_no_data():
    recs = scenario(FD.REPRODUCED)
    door_only = [r for r in recs if r["task"] == "door"]
    found = _suite(door_only)
    assert found["F4"].verdict == FD.NO_DATA
    assert _part(found["F1"], "Door").verdict == FD.REPRODUCED
    assert _part(found["F1"], "PickAndInsert").verdict == FD.NO_DATA
    assert found["F1"].verdict == FD.INCONCLUSIVE  # one part without data
    no_fixed = [r for r in door_only if r["policy"] == "bc_multiview"]
    part = _part(_suite(no_fixed)["F1"], "Door")
    assert part.verdict == FD.NO_DATA and part.notes == ["no records of π_f on Door in T_m"]
    assert _part(_suite(no_fixed)["F3"], "Door: π_f falls off").verdict == FD.NO_DATA
    # nothing of the suite's BC policies at all: one block, every finding no data
    model = FD.findings([])
    assert model[0].suite is None and all(f.verdict == FD.NO_DATA for f in model[0].findings)
    assert "every finding has no data" in FR.markdown(model)


def test_one_seed_is_inconclusive_whatever_the_value():
    recs = [r for r in scenario(FD.REPRODUCED) if r["seed"] == 1]
    found = _suite(recs)
    door = _part(found["F1"], "Door")
    assert door.values == pytest.approx([0.2]) and door.se is None and door.verdict == FD.INCONCLUSIVE
    assert all(f.verdict == FD.INCONCLUSIVE for f in found.values())


# --------------------------------------------------------------------------- in the report


class _Text(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.text = []

    def handle_data(self, data):
        self.text.append(data)


def test_report_writes_findings_md_and_the_page_section(tmp_path, capsys):
    runs, out = str(tmp_path / "runs"), str(tmp_path / "out")
    for r in scenario(FD.REPRODUCED):
        records.write_record(records.record_path(runs, SUITE, r["job"]), r)
    result = report.write_report(runs, out)
    with open(result["findings_md"], encoding="utf-8") as f:
        md = f.read()
    assert os.path.basename(result["findings_md"]) == "findings.md"
    assert "| Door | π_m − π_f in T_m | 200 | 3 | s1 +0.200, s2 +0.400, s3 +0.300 | 10 | +0.300 | 0.115 | " \
           "[+0.185, +0.415] | reproduced |" in md
    assert "### F4: Lift: little difference in T_m: **reproduced**" in md
    assert FD.BOUNDED_LOSS.text in md and FD.COMBINE_TEXT in md
    with open(result["index_html"], encoding="utf-8") as f:
        page = f.read()
    section = page[page.index("<h2>Findings</h2>"):]
    section = section[:section.index("</section>")]
    parser = _Text()
    parser.feed(section)
    text = "".join(parser.text)
    assert "s1 +0.200, s2 +0.400, s3 +0.300" in text and "[+0.185, +0.415]" in text
    # the summary table's 4, each finding's heading's 4, and the parts' 2 + 4 + 4 + 1
    assert section.count('class="verdict v-reproduced"') == 4 + 4 + 11
    assert 'href="findings.md"' in section
    # the same model gives both: every part's cells appear in the page's text
    for sf in result["findings"]:
        for f in sf.findings:
            for p in f.parts:
                for cell in FR.part_cells(p):
                    assert cell in text or cell.replace("_", "") in text.replace("_", ""), cell
    assert report.run(argparse.Namespace(runs=runs, out=out, suite=None, mixed_code=False)) == 0
    printed = capsys.readouterr().out
    assert "[synthetic] F1 π_m > π_f in T_m (Door, PickAndInsert): reproduced" in printed
