"""mv-bench report on synthetic eval records (made-up test numbers, not benchmark results)."""
import argparse
import csv
import html.parser
import json
import os

import numpy as np
import pytest
from PIL import Image

from mv_bench.analysis import feature_frames as FF
from mv_bench.analysis import feature_recording as FR
from mv_bench.harness import records

from mv_bench.report import feature_plots, page, page_check, write as report
from mv_bench.robots.placement import MULTIVIEW_YAW_BOUNDS
from mv_bench.tasks.labels import LABEL_ELSEWHERE, LABEL_GRIPPER, LABEL_NAMES

SUITE = "testsuite"
OUTSIDE_NAME = "ext<b>&co"  # an outside policy whose name must be escaped in the page


def _gif(path, colour):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    frames = [Image.new("RGB", (32, 24), colour), Image.new("RGB", (32, 24), (255, 255, 255))]
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=200, loop=0)


def _eval(runs, out, job, task, successes, episodes=10, suite=SUITE, videos=True, **fields):
    """Write one eval record (and its two GIFs under out/videos when ``videos``)."""
    fields.setdefault("eval_view", "multiview")
    fields.setdefault("yaw_range", None)
    rec_videos = {}
    if videos:
        stem = os.path.join("videos", suite, job.replace("/", "_"))
        rec_videos = {"success": stem + "_success.gif", "failure": stem + "_failure.gif"}
        _gif(os.path.join(out, rec_videos["success"]), (40, 160, 60))
        _gif(os.path.join(out, rec_videos["failure"]), (200, 40, 40))
    success = [k < successes for k in range(episodes)]
    # the provenance fields (code_fingerprint, git_commit, ...) replace what make_record stamps
    made_by = {k: fields.pop(k) for k in list(fields) if k in records.provenance()}
    record = records.make_record(
        "eval", suite, job, task, "test", 1.0, policy_source="test", env_seed=100, episodes=episodes,
        successes=successes, success_rate=successes / episodes, episode_success=success,
        episode_returns=[0.0] * episodes, episode_steps=[10] * episodes, episode_base_yaw=[0.0] * episodes,
        mean_base_yaw=0.0, videos=rec_videos, **fields)
    record.update(made_by)
    records.write_record(records.record_path(runs, suite, job), record)


def _bc(view):
    return {"policy": f"bc_{view}", "train_view": view,
            "train_yaw_range": list(MULTIVIEW_YAW_BOUNDS) if view == "multiview" else [0.0, 0.0]}


#: π_m in T_m with 50 demos: per-seed rates 0.6, 0.8, 1.0 -> mean 0.8, sample std 0.2, 2σ 0.4
KNOWN = {1: 6, 2: 8, 3: 10}
#: π_m OOD with 50 demos: (lo, hi) -> {seed: successes of 10}; per-range means 0.3, 0.9, 0.5 over widths
#: 0.2, 0.8, 0.1 -> (0.2*0.3 + 0.8*0.9 + 0.1*0.5) / 1.1 = 0.83 / 1.1
OOD_M = {(-0.8, -0.6): {1: 2, 2: 4}, (-0.6, 0.2): {1: 10, 2: 8}, (0.2, 0.3): {1: 5}}
OOD_F = {(-0.8, -0.6): {1: 0, 2: 0}, (-0.6, 0.2): {1: 3, 2: 5}, (0.2, 0.3): {1: 1}}


#: where the made-up feature analysis says its checkpoints were: a path of another machine
ELSEWHERE = "/work/elsewhere/results/policies"
#: the pixel (u, v) at which feature m0c0 of π_m sits on the frames (a black 64 x 48 image)
KEYPOINT_UV = (40.0, 12.0)


def _feature_analysis(folder):
    """A feature-analysis folder as mv-bench analyze-features writes it (made-up numbers):
    π_m's feature m0c0 qualifies on the gripper (on it in all 4 samples, at KEYPOINT_UV);
    π_f has none that qualifies, its m0c1 on the gripper half the time."""
    os.makedirs(folder)
    Image.new("RGB", (60, 40), (30, 90, 200)).save(os.path.join(folder, "features.png"))
    episodes = [{"seed": s, "base_pose": [0.0, 0.0, 0.0, yaw], "rule": "close", "anchor": 1, "start": 0, "stop": 2,
                 "steps_run": 5, "closest_approach_m": 0.02} for s, yaw in ((7, -0.1), (8, -0.4))]
    policy = {"members": 1, "channels_per_member": 2, "features": 2, "samples": 4, "dead": {"count": 0, "features": []},
              "episodes": episodes}
    pi_m = {**policy, "checkpoint": f"{ELSEWHERE}/pi_m.pth", "sha256": "ab" * 32, "qualifying": {"gripper": 1, "object": 0},
            "most_consistent": {"gripper": [{"feature": "m0c0", "hit_fraction": 1.0, "mean_activation": 3.0}],
                                "object": [{"feature": "m0c1", "hit_fraction": 0.0, "mean_activation": 1.0}]},
            "selected": [{"feature": "m0c0", "label": "gripper", "mean_activation": 3.0, "hit_fraction": 1.0, "hits": 4,
                          "volume_2sigma_cm3": 1.25}]}
    pi_f = {**policy, "checkpoint": f"{ELSEWHERE}/pi_f.pth", "sha256": "cd" * 32, "qualifying": {"gripper": 0, "object": 0},
            "most_consistent": {"gripper": [{"feature": "m0c1", "hit_fraction": 0.5, "mean_activation": 2.0}],
                                "object": [{"feature": "m0c0", "hit_fraction": 0.0, "mean_activation": 1.0}]},
            "selected": []}
    summary = {"task": "door", "episodes": 2, "steps": 2, "seeds": [7, 8], "view": "multiview", "date": "2026-01-01",
               "policies": {"pi_m": pi_m, "pi_f": pi_f}}
    with open(os.path.join(folder, "summary.json"), "w") as f:
        json.dump(summary, f)
    with open(os.path.join(folder, "summary.md"), "w") as f:
        f.write(f"# SSAM feature analysis: door\n\n- pi_m: `{ELSEWHERE}/pi_m.pth`\n")
    samples = {}
    for key, labels in (("pi_m", [LABEL_GRIPPER, LABEL_ELSEWHERE]), ("pi_f", [LABEL_ELSEWHERE, LABEL_GRIPPER])):
        rec = FR.PolicySamples(checkpoint="x.pth", n_members=1, n_channels=2)
        rec.episodes = [{**e, "image": np.zeros((48, 64, 3), np.uint8)} for e in episodes]
        for i in range(4):
            rec.episode.append(i // 2)
            rec.step.append(i % 2)
            rec.pixels.append(np.array([KEYPOINT_UV, (20.0, 30.0)]))
            rec.labels.append(np.array(labels if i % 2 == 0 or key == "pi_m" else [LABEL_ELSEWHERE] * 2))
        samples[key] = rec
    FF.save_keypoints(os.path.join(folder, FF.FILENAME), samples, {k: np.zeros((4, 2), bool) for k in samples},
                      LABEL_NAMES)


def _make_runs(root):
    runs, out = str(root / "runs"), str(root / "out")
    for view in ("multiview", "fixed"):
        for demos in (25, 50):
            for seed in (1, 2, 3):
                for eval_view in ("multiview", "fixed"):
                    if (view, demos, eval_view) == ("multiview", 50, "multiview"):
                        n = KNOWN[seed]
                    else:
                        n = (seed + demos // 25 + (view == "fixed") * 3 + (eval_view == "fixed")) % 11
                    _eval(runs, out, f"eval/door/{view}/{demos}demos/seed{seed}/{eval_view}", "door", n,
                          demos=demos, seed=seed, eval_view=eval_view, **_bc(view))
    for view, table in (("multiview", OOD_M), ("fixed", OOD_F)):
        for (lo, hi), seeds in table.items():
            for seed, n in seeds.items():
                _eval(runs, out, f"eval/door/{view}/50demos/seed{seed}/yaw{lo:+.2f}_{hi:+.2f}", "door", n,
                      demos=50, seed=seed, yaw_range=[lo, hi], videos=False, **_bc(view))
    for view in ("multiview", "fixed"):  # one demo count, one seed
        _eval(runs, out, f"eval/stack/{view}/25demos/seed1/multiview", "stack", 4 if view == "multiview" else 2,
              demos=25, seed=1, videos=False, **_bc(view))
    _eval(runs, out, "eval/door/ext", "door", 7, suite="outside", policy=OUTSIDE_NAME, train_view=None,
          train_yaw_range=None, demos=None, seed=None)
    train = {"train_view": "multiview", "demos": 50, "seed": 1, "members": 5, "epochs": 80,
             "best_epochs": [50, 43, 48, 50, 41], "stopped_early": True, "valid_loss": 0.0123, "device": "cpu",
             "checkpoint": "x.pth"}
    for view, fields in (("multiview", train), ("fixed", {"train_view": "fixed", "demos": 50, "seed": 1,
                                                            "epochs": 200, "best_epochs": [190]})):  # no device: older
        job = f"train/door/{view}/50demos/seed1"
        records.write_record(records.record_path(runs, SUITE, job),
                             records.make_record("train", SUITE, job, "door", "test", 125.0, **fields))
    _feature_analysis(os.path.join(out, "features", "door_ssam"))
    return runs, out


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    runs, out = _make_runs(tmp_path_factory.mktemp("report"))
    return runs, out, report.write_report(runs, out)


def _row(rows, **match):
    found = [w for w in rows if all(w[k] == v for k, v in match.items())]
    assert len(found) == 1, (match, found)
    return found[0]


def test_leaderboard_mean_and_two_sigma(made):
    runs, out, result = made
    row = _row(result["leaderboard"], task="door", policy="bc_multiview", eval_view="multiview", demos=50)
    assert row["success_mean"] == pytest.approx(0.8)
    assert row["success_2sigma"] == pytest.approx(0.4)
    assert (row["seeds"], row["episodes"], row["successes"]) == (3, 30, 24)
    single = _row(result["leaderboard"], task="stack", policy="bc_fixed")
    assert single["seeds"] == 1 and single["success_2sigma"] is None and single["success_mean"] == pytest.approx(0.2)
    # OOD records stay out of the leaderboard: door has 2 policies x 2 demos x 2 views, plus the outside one
    assert len([w for w in result["leaderboard"] if w["task"] == "door"]) == 9
    order = [(w["demos"], w["policy"], w["eval_view"]) for w in result["leaderboard"] if w["task"] == "door"]
    assert order[:4] == [(25, "bc_multiview", "multiview"), (25, "bc_multiview", "fixed"),
                         (25, "bc_fixed", "multiview"), (25, "bc_fixed", "fixed")]
    assert order[-1] == (None, OUTSIDE_NAME, "multiview")


def test_wilson_interval_on_hand_worked_cases():
    for (k, n), (lo, hi) in {(0, 10): (0.0, 0.2775), (5, 10): (0.2366, 0.7634), (3, 10): (0.1078, 0.6032),
                             (10, 10): (0.7225, 1.0), (24, 30): (0.6269, 0.9050)}.items():
        assert report.wilson_interval(k, n) == pytest.approx((lo, hi), abs=1e-4), (k, n)
    # symmetric, and narrowing as episodes grow
    assert report.wilson_interval(2, 10) == pytest.approx(tuple(1 - x for x in reversed(report.wilson_interval(8, 10))))
    widths = [np.subtract(*reversed(report.wilson_interval(n // 2, n))) for n in (10, 50, 200)]
    assert widths[0] > widths[1] > widths[2]
    with pytest.raises(ValueError):
        report.wilson_interval(0, 0)


def test_csv_parses_back(made):
    runs, out, result = made
    with open(result["leaderboard_csv"], newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(result["leaderboard"])
    row = [w for w in rows if (w["task"], w["policy"], w["eval_view"], w["demos"]) ==
           ("door", "bc_multiview", "multiview", "50")][0]
    assert float(row["success_mean"]) == pytest.approx(0.8)
    assert float(row["success_2sigma"]) == pytest.approx(0.4)
    assert (float(row["success_ci95_lo"]), float(row["success_ci95_hi"])) == pytest.approx((0.6269, 0.9050), abs=1e-4)
    assert row["seeds"] == "3" and row["label"] == "π_m"
    outside = [w for w in rows if w["policy"] == OUTSIDE_NAME][0]
    assert outside["demos"] == "" and outside["train_view"] == "" and outside["success_2sigma"] == ""


def test_markdown_names_and_provenance(made):
    runs, out, result = made
    text = result["leaderboard_md"]
    with open(os.path.join(out, "leaderboard.md"), encoding="utf-8") as f:
        assert f.read() == text
    hw = records.provenance()["hardware"]
    header = text.splitlines()[2]
    assert "outside" in header and SUITE in header and hw["cpu"] in header
    assert records.make_record("eval", "x", "j", "t", "h", 0)["created"][:10] in header
    assert "| testsuite | door | π_m | 50 | T_m | 0.80 | 0.40 | 0.63–0.90 | 3 | 30 |" in text
    assert "| testsuite | stack | π_f | 25 | T_m | 0.20 | n/a (1 seed) | 0.06–0.51 | 1 | 10 |" in text
    assert "| outside | door | ext\\<b\\>&co | — | T_m | 0.70 | n/a (1 seed) | 0.40–0.89 | 1 | 10 |" in text
    assert "## View robustness" in text


def test_a_policy_given_privileged_observations_has_its_own_marked_row(tmp_path):
    runs, out = str(tmp_path / "runs"), str(tmp_path / "out")
    for job, n, privileged in (("eval/mine/door/multiview", 3, False), ("eval/mine_all/door/multiview", 9, True)):
        _eval(runs, out, job, "door", n, suite="outside", videos=False, policy="mine", train_view=None,
              train_yaw_range=None, demos=None, seed=None, privileged=privileged)
    result = report.write_report(runs, out)
    rows = {w["privileged"]: w for w in result["leaderboard"]}
    assert set(rows) == {False, True} and (rows[False]["successes"], rows[True]["successes"]) == (3, 9)
    assert "| door | mine (privileged) | — | T_m | 0.90 |" in result["leaderboard_md"]
    assert "| door | mine | — | T_m | 0.30 |" in result["leaderboard_md"]
    with open(result["leaderboard_csv"], newline="") as f:
        assert sorted(w["privileged"] for w in csv.DictReader(f)) == ["False", "True"]
    with open(result["index_html"], encoding="utf-8") as f:
        assert "mine (privileged)" in f.read()


def test_records_of_different_code_are_refused_in_one_table_unless_asked_and_then_marked(tmp_path, capsys):
    runs, out = str(tmp_path / "runs"), str(tmp_path / "out")
    for seed, fingerprint, commit in ((1, "aaaaaaaaaaaaaaaa", "1" * 40), (2, "bbbbbbbbbbbbbbbb", "2" * 40)):
        _eval(runs, out, f"eval/door/multiview/50demos/seed{seed}/multiview", "door", 5, videos=False, demos=50,
              seed=seed, code_fingerprint=fingerprint, git_commit=commit, git_dirty=False, **_bc("multiview"))
    for r in records.load_records(runs):
        assert r["code_fingerprint"] in ("aaaaaaaaaaaaaaaa", "bbbbbbbbbbbbbbbb")
    code, err = _run_error(capsys, runs, out)
    assert code == 2 and err.count("\n") == 1
    assert "2 versions of the code (aaaaaaaaaaaaaaaa, bbbbbbbbbbbbbbbb)" in err and "--mixed-code" in err
    assert not os.path.exists(os.path.join(out, "leaderboard.md"))
    result = report.write_report(runs, out, mixed_code=True)
    assert {w["suite"] for w in result["leaderboard"]} == {f"{SUITE} @ 111111111111, code aaaaaaaa",
                                                           f"{SUITE} @ 222222222222, code bbbbbbbb"}
    assert [w["seeds"] for w in result["leaderboard"]] == [1, 1]  # never pooled across code
    assert f"| {SUITE} @ 111111111111, code aaaaaaaa | door | π_m |" in result["leaderboard_md"]
    with open(result["index_html"], encoding="utf-8") as f:
        page = f.read()
    assert "Code fingerprint" in page and "aaaaaaaaaaaaaaaa, bbbbbbbbbbbbbbbb" in page


def test_records_from_before_fingerprints_are_told_apart_by_their_commit(tmp_path, capsys):
    runs, out = str(tmp_path / "runs"), str(tmp_path / "out")
    for seed, commit in ((1, "1" * 40), (2, "2" * 40)):
        _eval(runs, out, f"eval/door/multiview/50demos/seed{seed}/multiview", "door", 5, videos=False, demos=50,
              seed=seed, code_fingerprint=None, git_commit=commit, **_bc("multiview"))
    code, err = _run_error(capsys, runs, out)
    assert code == 2 and f"commit {'1' * 40}" in err and f"commit {'2' * 40}" in err


def test_robustness_is_width_weighted(made):
    runs, out, result = made
    robust = _row(result["robustness"], policy="bc_multiview")
    assert robust["robustness"] == pytest.approx(0.83 / 1.1)  # not the plain mean of ranges, 1.7 / 3
    assert robust["ranges"] == 3 and robust["width_rad"] == pytest.approx(1.1) and robust["seeds"] == 2
    fixed = _row(result["robustness"], policy="bc_fixed")
    assert fixed["robustness"] == pytest.approx((0.2 * 0.0 + 0.8 * 0.4 + 0.1 * 0.1) / 1.1)
    with open(os.path.join(out, "robustness.csv"), newline="") as f:
        rows = {w["policy"]: w for w in csv.DictReader(f)}
    assert float(rows["bc_multiview"]["robustness"]) == pytest.approx(0.83 / 1.1)
    assert float(rows["bc_multiview"]["yaw_lo"]) == pytest.approx(-0.8)


def test_plots_are_valid_pngs(made):
    runs, out, result = made
    names = sorted(os.path.basename(p) for p in result["plots"])
    assert names == ["testsuite-door-demos.png", "testsuite-door-ood-50demos.png", "testsuite-stack-demos.png"]
    for path in result["plots"]:
        with open(path, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"
        with Image.open(path) as im:
            im.verify()
        with Image.open(path) as im:
            assert im.size[0] > 400 and len(np.unique(np.asarray(im.convert("L")))) > 10


class _Links(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.links = []

    def handle_starttag(self, tag, attrs):
        self.links += [v for k, v in attrs if k in ("href", "src") and v is not None]


def test_index_links_everything_relatively(made):
    runs, out, result = made
    with open(result["index_html"], encoding="utf-8") as f:
        page = f.read()
    parser = _Links()
    parser.feed(page)
    links = set(parser.links)
    for path in result["plots"]:
        assert os.path.relpath(path, out) in links
    videos = [v for r in records.load_records(runs, kind="eval") for v in r["videos"].values()]
    assert videos and all(v in links for v in videos)
    assert {"features/door_ssam/features.png", "features/door_ssam/summary.json", "features/door_ssam/keypoints.npz",
            "plots/features-door_ssam-keypoints.png"} <= links
    assert {"#leaderboard", "#features", "#provenance"} <= links  # the line of section links
    for link in links - {link for link in links if link.startswith("#")}:
        assert "://" not in link and not link.startswith(("/", "file:", "data:")), link
        assert os.path.exists(os.path.join(out, link)), link
    assert "ext&lt;b&gt;&amp;co" in page and OUTSIDE_NAME not in page
    assert "http:" not in page and "https:" not in page


def test_training_table_from_the_train_records(made):
    runs, out, result = made
    rows = result["training"]
    assert [w["label"] for w in rows] == ["π_m", "π_f"]
    assert rows[0]["best_epochs"] == "50 43 48 50 41" and rows[0]["device"] == "cpu" and rows[1]["device"] is None
    with open(result["training_csv"], newline="") as f:
        back = list(csv.DictReader(f))
    assert [(w["policy"], w["epochs"], w["members"], w["device"]) for w in back] == \
        [("bc_multiview", "80", "5", "cpu"), ("bc_fixed", "200", "", "")]
    with open(result["index_html"], encoding="utf-8") as f:
        page = f.read()
    section = page[page.index("<h2>Training</h2>"):]
    section = section[:section.index("</section>")]
    assert "50 43 48 50 41" in section and "0.01230" in section and ">2.1<" in section  # 125 s
    assert section.count("<tr>") == 3  # the header and two policies


def test_run_prints_markdown(made, capsys):
    runs, out, _ = made
    parser = argparse.ArgumentParser()
    report.add_arguments(parser)
    assert parser.parse_args([]).runs == "results/runs" and parser.parse_args([]).out == "results"
    args = parser.parse_args(["--runs", runs, "--out", out, "--suite", SUITE])
    assert report.run(args) == 0
    stdout = capsys.readouterr().out
    assert "| door | π_m | 50 | T_m | 0.80 | 0.40 | 0.63–0.90 | 3 | 30 |" in stdout and "outside" not in stdout


def _run_error(capsys, runs, out):
    code = report.run(argparse.Namespace(runs=str(runs), out=str(out), suite=None, mixed_code=False))
    err = capsys.readouterr().err
    return code, err


def test_run_bad_input(tmp_path, capsys):
    code, err = _run_error(capsys, tmp_path / "empty", tmp_path / "out")
    assert code == 2 and err.count("\n") == 1 and "no eval records" in err
    runs = tmp_path / "runs"
    _eval(str(runs), str(tmp_path / "out"), "eval/door/x", "door", 1, policy="p", videos=False, demos=None, seed=None)
    (runs / "foreign.json").write_text(json.dumps({"hello": "world"}))
    code, err = _run_error(capsys, runs, tmp_path / "out")
    assert code == 2 and err.count("\n") == 1 and "foreign.json" in err
    (runs / "foreign.json").write_text("{not json")
    code, err = _run_error(capsys, runs, tmp_path / "out")
    assert code == 2 and err.count("\n") == 1
    (runs / "foreign.json").unlink()
    _eval(str(runs), str(tmp_path / "out"), "eval/door/y", "door", 12, policy="p", videos=False, demos=None, seed=None)
    code, err = _run_error(capsys, runs, tmp_path / "out")  # 12 successes in 10 episodes
    assert code == 2 and err.count("\n") == 1 and "12 successes in 10 episodes" in err
    os.remove(records.record_path(str(runs), SUITE, "eval/door/y"))
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    code, err = _run_error(capsys, runs, blocker)
    assert code == 2 and err.count("\n") == 1 and "cannot write" in err


def _h2(page_text):
    class Headings(html.parser.HTMLParser):
        def __init__(self):
            super().__init__()
            self.open, self.found = False, []

        def handle_starttag(self, tag, attrs):
            self.open = tag == "h2"

        def handle_data(self, data):
            if self.open:
                self.found.append(data)
                self.open = False

    parser = Headings()
    parser.feed(page_text)
    return parser.found


def _section(page_text, key):
    start = page_text.index(f'<section id="{key}">')
    return page_text[start:page_text.index("</section>", start)]


def test_the_page_opens_on_its_leaderboard_and_plots(made):
    with open(made[2]["index_html"], encoding="utf-8") as f:
        text = f.read()
    assert _h2(text) == ["Leaderboard", "Plots", "View robustness", "Findings", "Training", "Rollout videos",
                         "Learned features", "Provenance"]
    assert "| door | π_m | 50 | T_m |" not in text and "0.63–0.90" in _section(text, "leaderboard")
    assert "testsuite-door-demos.png" in _section(text, "plots")


def test_feature_analysis_as_tables_and_keypoint_pictures_without_the_machine_s_paths(made):
    runs, out, result = made
    with open(result["index_html"], encoding="utf-8") as f:
        text = f.read()
    section = _section(text, "features")
    assert "<pre" not in text and "/work/" not in text and ELSEWHERE not in text  # summary.md is linked, not dumped
    assert "<code>pi_m.pth</code>" in section and "sha256 abababababab" in section
    # the selected feature's row: policy, feature, label, activation, hit fraction (hits/samples), 2σ volume
    assert ("<tr><td>π<sub>m</sub></td><td>m0c0</td><td>gripper</td><td class=\"num\">3</td>"
            "<td class=\"num\">1.00 (4/4)</td><td class=\"num\">1.25</td></tr>") in section
    assert "m0c1 0.50" in section and "close at step 1" in section and "-0.40" in section
    (picture,) = result["feature_plots"]
    assert picture == os.path.join(out, "plots", "features-door_ssam-keypoints.png")
    assert 'src="plots/features-door_ssam-keypoints.png"' in section
    # a feature qualifies, so the analysis's own figure draws keypoints and is shown, not folded away
    assert 'src="features/door_ssam/features.png"' in section and "draws no keypoints" not in section
    assert "(π_f: no feature qualifies; its (up to) three features most often on the gripper and on the object; "\
           "π_m: its selected features)" in section
    with Image.open(picture) as im:
        rgb = np.asarray(im.convert("RGB")).astype(int)
    # the drawn keypoints: π_m's gripper feature in the first blue, π_f's m0c1 too, on black frames
    blue = np.all(np.abs(rgb - (0x1F, 0x77, 0xB4)) <= 8, axis=-1)
    assert blue.sum() > 50


def test_drawn_features_are_the_selected_else_those_most_often_on_a_label():
    selected = {"selected": [{"feature": "m1c4", "label": "object"}], "most_consistent": {}}
    assert feature_plots.drawn_features(selected) == ([("m1c4", "object")], True)
    none = {"selected": [], "most_consistent": {
        "gripper": [{"feature": "m0c9", "hit_fraction": 0.76}, {"feature": "m0c1", "hit_fraction": 0.72}],
        "object": [{"feature": "m0c1", "hit_fraction": 0.1}, {"feature": "m0c2", "hit_fraction": 0.0}]}}
    assert feature_plots.drawn_features(none) == ([("m0c9", "gripper"), ("m0c1", "gripper")], False)
    assert feature_plots.feature_index("m1c4", 32) == 36
    with pytest.raises(ValueError):
        feature_plots.feature_index("c4", 32)


def test_findings_of_a_suite_of_one_seed_are_one_line_with_the_tables_folded(made, tmp_path):
    with open(made[2]["index_html"], encoding="utf-8") as f:  # three seeds: the tables, not folded
        decided = _section(f.read(), "findings")
    assert 'class="undecided"' not in decided and "<details>" not in decided and "F1" in decided
    runs, out = str(tmp_path / "runs"), str(tmp_path / "out")
    for view in ("multiview", "fixed"):
        for eval_view in ("multiview", "fixed"):
            _eval(runs, out, f"eval/door/{view}/50demos/seed1/{eval_view}", "door", 5, demos=50, seed=1,
                  eval_view=eval_view, videos=False, **_bc(view))
    result = report.write_report(runs, out)
    with open(result["index_html"], encoding="utf-8") as f:
        section = _section(f.read(), "findings")
    line = section[:section.index("<details>")]
    assert line.count("<p") == 1 and "no verdict is possible with 1 seed per condition" in line
    assert "at least 2 seeds" in line and "4 findings read" in line
    folded = section[section.index("<details>"):]
    assert "F1" in folded and "F4" in folded and folded.rstrip().endswith("</details>")


def test_a_registered_section_appears_on_the_page(made, tmp_path, monkeypatch):
    def eval_count(c):
        """A made-up section: how many eval records the page is made from."""
        return f"<p>{len(c.records)} eval records, {len(c.rows)} leaderboard rows</p>"

    monkeypatch.setattr(page, "SECTIONS", [*page.SECTIONS, page.Section("counts", "Counts", eval_count)])
    runs, _, first = made
    result = report.write_report(runs, str(tmp_path / "out"))
    with open(result["index_html"], encoding="utf-8") as f:
        text = f.read()
    n = len(records.load_records(runs, kind="eval"))
    assert _h2(text)[-1] == "Counts" and '<a href="#counts">Counts</a>' in text
    assert f"<p>{n} eval records, {len(first['leaderboard'])} leaderboard rows</p>" in _section(text, "counts")


def test_a_section_without_a_body_is_left_out(made, tmp_path, monkeypatch):
    monkeypatch.setattr(page, "SECTIONS", [page.Section("leaderboard", "Leaderboard", page.leaderboard_section),
                                           page.Section("empty", "Empty", lambda c: None)])
    result = report.write_report(made[0], str(tmp_path / "out"))
    with open(result["index_html"], encoding="utf-8") as f:
        text = f.read()
    assert _h2(text) == ["Leaderboard"] and "#empty" not in text


def _need_chromium():
    """Chromium's path; without it the test fails under CI (MV_BENCH_CI=1) and is skipped elsewhere."""
    exe = page_check.chromium_path()
    if exe is None:
        if os.environ.get("MV_BENCH_CI") == "1":
            pytest.fail("Chromium not found, and MV_BENCH_CI=1: the page check must run in a browser under CI")
        pytest.skip("no chromium")
    return exe


def test_screenshot_is_not_blank(made, tmp_path):
    _need_chromium()
    runs, out, result = made
    png = page_check.screenshot(result["index_html"], str(tmp_path / "page.png"), width=1000, height=1400)
    with Image.open(png) as im:
        assert im.size == (1000, 1400)
        assert len(np.unique(np.asarray(im.convert("L")))) > 2


def test_screenshot_without_chromium(monkeypatch, tmp_path):
    monkeypatch.setattr(page_check, "chromium_path", lambda: None)
    with pytest.raises(page_check.PageCheckError, match="Chromium not found"):
        page_check.screenshot(str(tmp_path / "x.html"), str(tmp_path / "x.png"))


def test_without_chromium_the_page_check_fails_under_ci_and_is_skipped_elsewhere(monkeypatch):
    monkeypatch.setattr(page_check, "chromium_path", lambda: None)
    monkeypatch.setenv("MV_BENCH_CI", "1")
    with pytest.raises(pytest.fail.Exception, match="MV_BENCH_CI=1"):
        _need_chromium()
    monkeypatch.delenv("MV_BENCH_CI")
    with pytest.raises(pytest.skip.Exception):
        _need_chromium()
