"""``mv-bench report``: leaderboard tables, plots and a static HTML page from eval records.

    mv-bench report [--runs results/runs] [--out results] [--suite NAME] [--mixed-code]

Input: the ``eval`` run records under ``--runs`` (see :mod:`mv_bench.harness.records`).
Output, in ``--out``::

    leaderboard.md        provenance line, the leaderboard and the view-robustness table
    findings.md           the paper's findings F1-F4: per-seed paired differences, mean
                          ± 2 SE and a verdict by the rules of docs/findings.md
                          (:mod:`mv_bench.report.findings`); with view sets, also the
                          held-out questions H1, H2 (:mod:`mv_bench.report.heldout`)
    leaderboard.csv       one row per (suite, task, policy, train_view, eval_view, demos)
    robustness.csv        one row per (suite, task, policy, demos)
    training.csv          one row per trained policy (the ``train`` records): epochs, best
                          epochs, early stop, validation loss, device, wall time
    plots/*.png           per task: success vs demos (Fig. 6 style), OOD success vs yaw (Fig. 9)
    plots/features-*.png  per learned-feature analysis found in ``<out>/features/*/`` with a
                          ``keypoints.npz``: its keypoints drawn on the recorded camera frames
    index.html            all of it on one page, the leaderboard and plots first, with the rollout
                          GIFs and the learned-feature analyses (their summary.json as tables,
                          the keypoint picture and features.png shown); every link is relative,
                          so the folder can be copied, and no path of the machine a run was
                          made on is shown

Statistics. A *seed* is one trained policy (records with the same ``seed``; an outside
policy's null seed counts as one). A seed's success rate is its successes over its
episodes (its record's ``success_rate``; several records of one seed in one condition are
pooled). The leaderboard shows the mean of the seeds' rates and a 2σ band: twice the
sample standard deviation (ddof=1) over seeds, "n/a" with a single seed. Beside them,
the 95% Wilson score interval of the pooled episodes' success rate
(:func:`wilson_interval`) says how much the episodes alone leave open (with 10 episodes
a rate of 0.3 is anything from 0.11 to 0.60), whatever the number of seeds. The
view-robustness score of a policy is its OOD success averaged over the yaw ranges
weighted by range width: per range the mean over seeds, then sum(width * mean) /
sum(width), i.e. the area under the success-vs-yaw step curve over the total width.
Beside it, each policy's interpolation and extrapolation scores: its OOD success between
its training yaws and outside them, mean ± 2 SE over seeds (:mod:`mv_bench.report.heldout`
defines them); with view-set policies (held-out-view suites) a plot per task marks each
policy's training yaws (:mod:`mv_bench.report.heldout_plot`).

Code. Every table holds records of one code fingerprint (:mod:`mv_bench.provenance`):
records made by different code are refused, unless ``--mixed-code``, which keeps the
versions apart as if they were suites named ``<suite> @ <commit>, code <fingerprint>``.
The provenance block names the fingerprints and commits.

Video paths in records are relative to the results folder; the page links them relative
to ``--out``, so ``--out`` should be that folder (the default).

Modules (in mv_bench.report), each of the outputs rendered from one row model:

    model           the rows and their statistics (the rules above)
    text            the tables' headers, notes and cells; leaderboard.md; the CSV files
    plots           plots/*.png
    page            index.html: its sections, one function and one registry line each
                    (page.SECTIONS): the same tables in HTML, plots, findings, videos
    feature_section the learned-feature analyses' part of the page; feature_plots: their
                    keypoint pictures
    findings        F1-F4; findings_render: findings.md and the page's Findings section
    heldout         interpolation / extrapolation scores, the held-out questions H1 and H2;
                    heldout_plot: their plot
    markup          Markdown and HTML tables and escaping, shared by all of them
"""
from __future__ import annotations

import os
import sys

from mv_bench.harness.records import RecordError, load_records
from mv_bench.provenance import code_identity, commit_text
from mv_bench.report import feature_plots as _feature_plots
from mv_bench.report import feature_section as _feature_section
from mv_bench.report import findings as _findings
from mv_bench.report import findings_render as _findings_render
from mv_bench.report import heldout as _heldout
from mv_bench.report.model import (LEADERBOARD_FIELDS, ROBUSTNESS_FIELDS, TRAINING_FIELDS, check, label, leaderboard,
                                   ood_curves, provenance, robustness, training, wilson_interval)
from mv_bench.report.page import Context, page
from mv_bench.report.plots import make_plots
from mv_bench.report.text import markdown, write_csv
from mv_bench.report.vocabulary import POLICY_NAMES, VIEW_NAMES

PROG = "mv-bench report"


class ReportError(Exception):
    """Nothing to report on, or input the report cannot use (one-line message)."""


def _write(path: str, text: str) -> str:
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)
    return path


def _mark_code(everything: list, records: list, where: str, mixed_code: bool) -> None:
    """Refuse eval ``records`` from more than one version of the code (their
    :func:`mv_bench.provenance.code_identity`) unless ``mixed_code``; then name each
    record's code in its suite (``"quick @ 5037d9297c57, code 1a2b3c4d"``), so that every
    table, plot and finding keeps the versions apart and every row says its commit."""
    identities = {code_identity(r) for r in records}
    if len(identities) < 2:
        return
    if not mixed_code:
        raise ReportError(f"the eval records under {where} were made by {len(identities)} versions of the code "
                          f"({', '.join(sorted(identities))}); one table mixes them only with --mixed-code, which "
                          "marks every row with its commit")
    for r in everything:
        fingerprint = r.get("code_fingerprint")
        r["suite"] = (f"{r['suite']} @ {commit_text(r.get('git_commit'), r.get('git_dirty'))}"
                      + (f", code {fingerprint[:8]}" if fingerprint else ""))


def write_report(runs_dir: str = "results/runs", out_dir: str = "results", suite: str | None = None,
                 mixed_code: bool = False) -> dict:
    """Read the eval records under ``runs_dir`` (one ``suite``, or all) and write the
    report into ``out_dir`` (see module docstring). Records of more than one code
    fingerprint are a :class:`ReportError` unless ``mixed_code`` (:func:`_mark_code`). Returns ``leaderboard_md`` (the
    markdown text), the paths ``leaderboard_md_path``, ``leaderboard_csv``,
    ``robustness_csv``, ``training_csv``, ``index_html`` and ``plots`` (list), and the rows
    ``leaderboard``, ``robustness`` and ``training``; ``findings`` (the model of
    :func:`mv_bench.report.findings.findings`) and ``findings_md`` (its path);
    ``feature_plots``, the keypoint pictures' paths. Raises
    :class:`ReportError` with no eval records, :class:`RecordError` for a file that is not
    a usable record, OSError when ``out_dir`` cannot be written."""
    everything = load_records(runs_dir, suite=suite)
    records = [r for r in everything if r["kind"] == "eval"]
    if not records:
        where = f"{runs_dir} (suite {suite})" if suite else runs_dir
        raise ReportError(f"no eval records under {where}")
    for r in records:
        check(r)
    _mark_code(everything, records, runs_dir, mixed_code)
    rows = leaderboard(records)
    curves = ood_curves(records)
    robust = robustness(curves)
    prov = provenance(records)
    os.makedirs(out_dir, exist_ok=True)
    text = markdown(rows, robust, prov)
    md_path = _write(os.path.join(out_dir, "leaderboard.md"), text)
    csv_path = os.path.join(out_dir, "leaderboard.csv")
    write_csv(csv_path, LEADERBOARD_FIELDS, rows)
    robust_path = os.path.join(out_dir, "robustness.csv")
    write_csv(robust_path, ROBUSTNESS_FIELDS, robust)
    trained = training([r for r in everything if r["kind"] == "train"])
    training_path = os.path.join(out_dir, "training.csv")
    write_csv(training_path, TRAINING_FIELDS, trained)
    plots = make_plots(os.path.join(out_dir, "plots"), rows, curves)
    found = _findings.findings(records)
    for sf in found:
        sf.findings += _heldout.questions({k: c for k, c in curves.items() if k[0] == sf.suite})
    findings_path = _write(os.path.join(out_dir, "findings.md"), _findings_render.markdown(found))
    features = _feature_section.analyses(out_dir)
    for analysis in features:
        analysis.picture = _feature_plots.keypoint_plot(os.path.join(out_dir, "plots"), analysis)
    index = _write(os.path.join(out_dir, "index.html"),
                   page(Context(records, rows, robust, plots, prov, out_dir, trained, found, features)))
    return {"leaderboard_md": text, "leaderboard_md_path": md_path, "leaderboard_csv": csv_path,
            "robustness_csv": robust_path, "training_csv": training_path, "index_html": index,
            "plots": [p for p, _ in plots], "leaderboard": rows, "robustness": robust, "training": trained,
            "findings": found, "findings_md": findings_path,
            "feature_plots": [a.picture[0] for a in features if a.picture is not None]}


def add_arguments(parser) -> None:
    """The ``mv-bench report`` options (for a parser or a CLI subparser)."""
    parser.add_argument("--runs", default="results/runs",
                        help="run-records folder (default results/runs), or the runs of a storage: "
                             "s3://BUCKET/PREFIX/results/runs (only the records are fetched)")
    parser.add_argument("--out", default="results", help="output folder, the results folder (default results)")
    parser.add_argument("--suite", default=None, help="report on this suite only (default: every suite)")
    parser.add_argument("--mixed-code", action="store_true",
                        help="allow records made by different code in one report; every row is marked with its commit")


def run(args) -> int:
    """Write the report for parsed ``args`` and print the leaderboard markdown; a one-line
    error and exit code 2 on bad input (no records, a file that is not a record, an
    unwritable output folder)."""
    from mv_bench.harness import staging, storage

    try:
        with staging.records_from(args.runs, args.suite) as runs:  # a storage URI: its records, fetched
            result = write_report(runs, args.out, args.suite, args.mixed_code)
    except (ReportError, RecordError, storage.StorageError) as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"{PROG}: error: cannot write the report to {args.out}: {err.strerror or err}", file=sys.stderr)
        return 2
    print(result["leaderboard_md"], end="")
    print("\nFindings (" + result["findings_md"] + "):")
    for line in _findings_render.summary_lines(result["findings"]):
        print("  " + line)
    print(f"\nreport: {result['index_html']}")
    return 0


def main(argv=None) -> int:
    """``python -m mv_bench.report.write``: the same as ``mv-bench report``."""
    import argparse

    parser = argparse.ArgumentParser(prog=PROG, description="Leaderboard tables, plots and an HTML page")
    add_arguments(parser)
    return run(parser.parse_args(sys.argv[1:] if argv is None else argv))


__all__ = ["PROG", "ReportError", "write_report", "add_arguments", "run", "main", "POLICY_NAMES", "VIEW_NAMES",
           "LEADERBOARD_FIELDS", "ROBUSTNESS_FIELDS", "TRAINING_FIELDS", "wilson_interval", "label", "leaderboard",
           "ood_curves", "robustness", "training", "provenance", "markdown", "make_plots", "page"]


if __name__ == "__main__":
    sys.exit(main())
