"""The paper's findings, measured from the eval records, with verdicts by rules fixed in advance.

Ablett et al. (2021) make four claims that the benchmark can test (docs/findings.md,
"Findings and their verdict rules", says the same in words):

F1  π_m > π_f in T_m, on Door and on PickAndInsert                      (superiority)
F2  in T_f, π_m loses nothing or little to π_f (Lift, Stack, PickAndInsert, Door)
                                                                        (bounded loss)
F3  π_f falls off as |b_φ| grows, while π_m holds across its training range
    (Door, PickAndInsert; over the OOD sweep)          (superiority and bounded loss)
F4  on Lift, little difference between π_m and π_f in T_m                (equivalence)

Each part of a finding is one per-seed quantity (for F1, F2, F4 the paired difference
``d_s`` = π_m's success rate − π_f's, seed s, on the same episodes; for F3 a contrast
within one policy over yaw ranges), summarised as mean ± 2 SE over seeds, SE =
sd(ddof=1)/sqrt(n), and given a verdict by its rule. This module is statistics and the
data model only; :mod:`mv_bench.report.findings_render` writes it as Markdown and HTML.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from mv_bench.report.vocabulary import PI_F, PI_M, POLICY_NAMES, task_name, view_name

#: the smallest difference in success rate worth reporting
DELTA = 0.10
#: the interval is mean ± Z standard errors (the paper's two-sigma convention)
Z = 2.0
#: fewer seeds than this: no standard error, the verdict is inconclusive
MIN_SEEDS = 2
#: F3's far group: ranges whose midpoint has |b_φ| at least this (radians)
FAR_ABS_YAW = 0.5
#: tolerance for yaw comparisons (radians): base yaws of paired episodes, range edges
YAW_TOL = 1e-6

REPRODUCED, NOT_REPRODUCED, INCONCLUSIVE, NO_DATA = "reproduced", "not reproduced", "inconclusive", "no data"
VERDICTS = (REPRODUCED, NOT_REPRODUCED, INCONCLUSIVE)
#: where a finding's claim comes from: the paper, or a question of ours stated in advance
PAPER, QUESTION = "Paper", "Question"
#: how a question's verdicts read (a claim of ours is not "reproduced")
QUESTION_WORDS = {REPRODUCED: "holds", NOT_REPRODUCED: "does not hold"}


# --------------------------------------------------------------------------- statistics


def mean_se(values) -> tuple:
    """(mean, standard error of the mean = sd(ddof=1) / sqrt(n)); the SE is None with
    fewer than two values, the mean None with none."""
    values = np.asarray(list(values), dtype=float)
    if values.size == 0:
        return None, None
    mean = float(values.mean())
    if values.size < 2:
        return mean, None
    return mean, float(values.std(ddof=1) / math.sqrt(values.size))


def interval(mean, se, z: float = Z) -> tuple:
    """(mean − z SE, mean + z SE), or (None, None) without an SE."""
    if mean is None or se is None:
        return None, None
    return mean - z * se, mean + z * se


# --------------------------------------------------------------------------- rules


@dataclasses.dataclass(frozen=True)
class Rule:
    """A verdict rule: ``kind`` is "superiority", "bounded_loss" or "equivalence";
    ``text`` says it in one line."""

    kind: str
    text: str

    def verdict(self, values, delta: float = DELTA) -> str:
        """The verdict for per-seed ``values`` (see docs/findings.md, "The three rules")."""
        values = [float(v) for v in values]
        if len(values) < MIN_SEEDS:
            return INCONCLUSIVE
        lo, hi = interval(*mean_se(values))
        if self.kind == "superiority":
            if hi < delta:
                return NOT_REPRODUCED
            if lo > 0 and all(v > 0 for v in values):
                return REPRODUCED
            return INCONCLUSIVE
        if self.kind == "bounded_loss":
            if lo > -delta:
                return REPRODUCED
            if hi < -delta:
                return NOT_REPRODUCED
            return INCONCLUSIVE
        if self.kind == "equivalence":
            if -delta < lo and hi < delta:
                return REPRODUCED
            if lo > delta or hi < -delta:
                return NOT_REPRODUCED
            return INCONCLUSIVE
        raise ValueError(f"unknown rule kind {self.kind!r}")


_FEW = f"fewer than {MIN_SEEDS} seeds: inconclusive"
SUPERIORITY = Rule("superiority", f"not reproduced if mean + 2 SE < δ = {DELTA:.2f}; reproduced if mean − 2 SE > 0 "
                                  f"and every seed > 0; otherwise inconclusive; {_FEW}")
BOUNDED_LOSS = Rule("bounded_loss", f"reproduced if mean − 2 SE > −δ = −{DELTA:.2f} (a loss of δ or more ruled "
                                    f"out; not a claim of equality); not reproduced if mean + 2 SE < −δ; otherwise "
                                    f"inconclusive; {_FEW}")
EQUIVALENCE = Rule("equivalence", f"reproduced if the interval lies within ±δ = ±{DELTA:.2f}; not reproduced if "
                                  f"mean − 2 SE > δ or mean + 2 SE < −δ; otherwise inconclusive; {_FEW}")
COMBINE_TEXT = ("no data if no part has data; not reproduced if any part is not reproduced; reproduced if every part "
                "is; otherwise inconclusive")
#: :data:`COMBINE_TEXT` for a question's parts (:data:`QUESTION_WORDS`)
QUESTION_COMBINE_TEXT = ("no data if no part has data; does not hold if any part does not hold; holds if every part "
                         "holds; otherwise inconclusive")


def combine(verdicts) -> str:
    """One verdict for a finding from its parts' (see :data:`COMBINE_TEXT`)."""
    verdicts = list(verdicts)
    if not verdicts or all(v == NO_DATA for v in verdicts):
        return NO_DATA
    if any(v == NOT_REPRODUCED for v in verdicts):
        return NOT_REPRODUCED
    if all(v == REPRODUCED for v in verdicts):
        return REPRODUCED
    return INCONCLUSIVE


# --------------------------------------------------------------------------- data model


@dataclasses.dataclass
class Part:
    """One measured quantity of a finding: per-seed ``values`` (seed order), the paired
    ``episodes`` each rests on, their summary and verdict, or ``verdict`` NO_DATA with the
    reason in ``notes``. ``quantity`` and ``label`` are plain text (π_m, T_f, b_φ)."""

    label: str
    quantity: str
    task: str
    rule: Rule
    demos: int | None = None
    seeds: list = dataclasses.field(default_factory=list)
    values: list = dataclasses.field(default_factory=list)
    episodes: list = dataclasses.field(default_factory=list)
    notes: list = dataclasses.field(default_factory=list)
    mean: float | None = None
    se: float | None = None
    lo: float | None = None
    hi: float | None = None
    verdict: str = NO_DATA

    def finish(self) -> "Part":
        """Fill in the summary and the verdict from ``values`` (NO_DATA without any)."""
        if not self.values:
            self.verdict = NO_DATA
            return self
        self.mean, self.se = mean_se(self.values)
        self.lo, self.hi = interval(self.mean, self.se)
        self.verdict = self.rule.verdict(self.values)
        if self.se is None:
            self.notes.append(f"{len(self.values)} seed: no standard error, so inconclusive whatever the value")
        return self


@dataclasses.dataclass
class Finding:
    """One of the paper's findings: ``key`` ("F1"), ``title``, the paper's ``claim`` (a
    quote or close paraphrase with its section), its ``parts`` and the combined
    ``verdict``. ``source`` :data:`PAPER`, or :data:`QUESTION` for a question of ours with
    a claim stated in advance (the held-out questions), whose verdicts read holds / does
    not hold (:data:`QUESTION_WORDS`)."""

    key: str
    title: str
    claim: str
    parts: list
    verdict: str = NO_DATA
    source: str = PAPER

    def finish(self) -> "Finding":
        self.verdict = combine(p.verdict for p in self.parts)
        return self


@dataclasses.dataclass
class SuiteFindings:
    """The findings of one suite (``suite`` None: the records had no suite with BC policies)."""

    suite: str | None
    findings: list
    records: int = 0
    #: the most BC seeds (π_m or π_f) that any one condition of the suite's records holds
    seeds: int = 0

    @property
    def decidable(self) -> bool:
        """Whether any finding can reach a verdict: some condition has ``MIN_SEEDS`` seeds."""
        return self.seeds >= MIN_SEEDS


# --------------------------------------------------------------------------- from records


def _yaw_key(record):
    yaw = record.get("yaw_range")
    return None if yaw is None else (float(yaw[0]), float(yaw[1]))


def _index(records: list) -> dict:
    """{(task, policy, demos, eval_view, yaw key): {seed: [records]}} of BC eval records."""
    index = {}
    for r in records:
        if r.get("policy") in (PI_M, PI_F):
            key = (r["task"], r["policy"], r.get("demos"), r["eval_view"], _yaw_key(r))
            index.setdefault(key, {}).setdefault(r.get("seed"), []).append(r)
    return index


def _seed_text(seed) -> str:
    return f"seed {seed}"


def _one(records: list, part: Part, seed, what: str):
    """The single record of a seed in a condition, or None with a note."""
    if len(records) != 1:
        part.notes.append(f"{_seed_text(seed)}: {len(records)} records of {what}; left out")
        return None
    return records[0]


def _outcomes(record) -> list | None:
    success = record.get("episode_success")
    if not isinstance(success, list) or len(success) != record["episodes"]:
        return None
    return [bool(s) for s in success]


def paired_difference(rec_m: dict, rec_f: dict) -> tuple:
    """(π_m's rate − π_f's rate over the episodes both have, that number of episodes,
    problem) for two eval records of one condition and seed; ``problem`` is None, or says
    why they cannot be paired (the difference is then None): other env seeds, missing
    per-episode outcomes, or base yaws that differ (other initial conditions)."""
    if rec_m.get("env_seed") != rec_f.get("env_seed"):
        return None, 0, f"env seeds differ ({rec_m.get('env_seed')} vs {rec_f.get('env_seed')})"
    sm, sf = _outcomes(rec_m), _outcomes(rec_f)
    if sm is None or sf is None:
        return None, 0, "a record lacks per-episode outcomes (episode_success)"
    n = min(len(sm), len(sf))
    ym, yf = rec_m.get("episode_base_yaw"), rec_f.get("episode_base_yaw")
    if isinstance(ym, list) and isinstance(yf, list) and len(ym) >= n and len(yf) >= n:
        if n and float(np.max(np.abs(np.subtract(ym[:n], yf[:n])))) > YAW_TOL:
            return None, 0, "the episodes' base yaws differ (not the same initial conditions)"
    return float(np.mean(sm[:n]) - np.mean(sf[:n])), n, None


def view_part(index: dict, task: str, eval_view: str, label: str, quantity: str, rule: Rule) -> Part:
    """π_m − π_f in ``eval_view`` on ``task``, per seed on the same episodes, at the
    largest demo count where both policies have records of the condition."""
    part = Part(label=label, quantity=quantity, task=task, rule=rule)
    both = sorted({d for (t, p, d, v, y) in index if (t, p, v, y) == (task, PI_M, eval_view, None)}
                  & {d for (t, p, d, v, y) in index if (t, p, v, y) == (task, PI_F, eval_view, None)},
                  key=lambda d: (d is None, d or 0))
    if not both:
        have = {p for (t, p, d, v, y) in index if (t, v, y) == (task, eval_view, None)}
        missing = [POLICY_NAMES[p] for p in (PI_M, PI_F) if p not in have]
        where = f"on {task_name(task)} in {view_name(eval_view)}"
        part.notes.append(f"no records of {' and '.join(missing)} {where}" if missing else
                          f"no demo count with records of both π_m and π_f {where}")
        return part
    part.demos = both[-1]
    by_m = index[(task, PI_M, part.demos, eval_view, None)]
    by_f = index[(task, PI_F, part.demos, eval_view, None)]
    for seed in sorted(set(by_m) ^ set(by_f), key=str):
        part.notes.append(f"{_seed_text(seed)}: only {'π_m' if seed in by_m else 'π_f'} has records; left out")
    for seed in sorted(set(by_m) & set(by_f), key=lambda s: (s is None, str(s))):
        rec_m = _one(by_m[seed], part, seed, "π_m")
        rec_f = _one(by_f[seed], part, seed, "π_f")
        if rec_m is None or rec_f is None:
            continue
        diff, n, problem = paired_difference(rec_m, rec_f)
        if problem:
            part.notes.append(f"{_seed_text(seed)}: {problem}; left out")
            continue
        if rec_m["episodes"] != rec_f["episodes"]:
            part.notes.append(f"{_seed_text(seed)}: {rec_m['episodes']} vs {rec_f['episodes']} episodes; the first "
                              f"{n} of each paired")
        part.seeds.append(seed)
        part.values.append(diff)
        part.episodes.append(n)
    if not part.values:
        part.notes.append("no seed could be paired")
    return part.finish()


def _mid(yaw) -> float:
    return (yaw[0] + yaw[1]) / 2.0


def yaw_groups(ranges, train_range=None) -> dict:
    """F3's groups of yaw ranges (sorted lists of (lo, hi)): ``near`` (containing 0),
    ``far`` (midpoint |b_φ| >= FAR_ABS_YAW) and, given π_m's ``train_range`` (lo, hi),
    ``in_training`` (midpoint inside it, near ones excluded)."""
    ranges = sorted(set(ranges))
    near = [y for y in ranges if y[0] <= YAW_TOL and y[1] >= -YAW_TOL]
    groups = {"near": near, "far": [y for y in ranges if abs(_mid(y)) >= FAR_ABS_YAW - YAW_TOL]}
    if train_range is not None:
        lo, hi = train_range
        groups["in_training"] = [y for y in ranges if y not in near and lo - YAW_TOL <= _mid(y) <= hi + YAW_TOL]
    return groups


def _ranges_text(ranges) -> str:
    return ", ".join(f"[{lo:+.2f}, {hi:+.2f}]" for lo, hi in ranges)


def ood_part(index: dict, task: str, policy: str, label: str, quantity: str, rule: Rule, plus: str,
             minus: str) -> Part:
    """A within-policy contrast over the OOD sweep of ``policy`` on ``task``: per seed,
    the mean success rate of the ranges of group ``plus`` minus that of group ``minus``
    (see :func:`yaw_groups`), at the largest demo count with OOD records of the policy."""
    part = Part(label=label, quantity=quantity, task=task, rule=rule)
    sweeps = {}
    for (t, p, d, v, y), by_seed in index.items():
        if (t, p) == (task, policy) and y is not None:
            sweeps.setdefault(d, {})[y] = by_seed
    name = POLICY_NAMES[policy]
    if not sweeps:
        part.notes.append(f"no OOD (yaw-range) records of {name} on {task_name(task)}")
        return part
    part.demos = sorted(sweeps, key=lambda d: (d is None, d or 0))[-1]
    sweep = sweeps[part.demos]
    train = None
    if "in_training" in (plus, minus):
        trains = {tuple(float(v) for v in r["train_yaw_range"]) for by_seed in sweep.values()
                  for rs in by_seed.values() for r in rs if r.get("train_yaw_range") is not None}
        if len(trains) != 1:
            part.notes.append(f"{name}'s records name {len(trains)} training yaw ranges; need exactly one")
            return part
        train = trains.pop()
    groups = yaw_groups(sweep, train)
    for g in (plus, minus):
        if not groups[g]:
            part.notes.append(f"no yaw range of the sweep is in the {g.replace('_', ' ')} group")
            return part
    part.notes.append(f"{plus.replace('_', ' ')}: {_ranges_text(groups[plus])}; "
                      f"{minus.replace('_', ' ')}: {_ranges_text(groups[minus])}")
    needed = groups[plus] + groups[minus]
    seeds = set().union(*(sweep[y].keys() for y in needed))
    for seed in sorted(seeds, key=lambda s: (s is None, str(s))):
        missing = [y for y in needed if seed not in sweep[y]]
        if missing:
            part.notes.append(f"{_seed_text(seed)}: no record of {_ranges_text(missing)}; left out")
            continue
        recs = {y: _one(sweep[y][seed], part, seed, f"[{y[0]:+.2f}, {y[1]:+.2f}]") for y in needed}
        if any(r is None for r in recs.values()):
            continue
        rate = {y: r["successes"] / r["episodes"] for y, r in recs.items()}
        part.seeds.append(seed)
        part.values.append(float(np.mean([rate[y] for y in groups[plus]]) - np.mean([rate[y] for y in groups[minus]])))
        part.episodes.append(int(sum(r["episodes"] for r in recs.values())))
    if not part.values:
        part.notes.append("no seed has every range")
    return part.finish()


F1_TASKS = ("door", "pick_and_insert")
F2_TASKS = ("lift", "stack", "pick_and_insert", "door")
F3_TASKS = ("door", "pick_and_insert")
F4_TASKS = ("lift",)


def suite_findings(index: dict) -> list:
    """F1-F4 (:class:`Finding`, finished) from one suite's :func:`_index`."""
    f1 = Finding("F1", "π_m > π_f in T_m (Door, PickAndInsert)",
                 "the benefits of a multiview policy are much clearer in PickAndInsert and Door, where the fixed-base "
                 "policy fails often in the multiview case (Sec. V-A, Fig. 6)",
                 [view_part(index, t, "multiview", task_name(t), "π_m − π_f in T_m", SUPERIORITY) for t in F1_TASKS])
    f2 = Finding("F2", "in T_f, π_m loses at most a little to π_f",
                 "multiview policies outperform fixed-base ones in multiview settings with either no or only minor "
                 "detriment in a fixed-base environment (Fig. 6); π_m loses a small amount in T_f on Door (Sec. V-A)",
                 [view_part(index, t, "fixed", task_name(t), "π_m − π_f in T_f", BOUNDED_LOSS) for t in F2_TASKS])
    parts = []
    for t in F3_TASKS:
        parts.append(ood_part(index, t, PI_F, f"{task_name(t)}: π_f falls off", "π_f: near − far (|b_φ| ≥ 0.5)",
                              SUPERIORITY, "near", "far"))
        parts.append(ood_part(index, t, PI_M, f"{task_name(t)}: π_m holds", "π_m: in training range − near",
                              BOUNDED_LOSS, "in_training", "near"))
    f3 = Finding("F3", "π_f falls off as |b_φ| grows, π_m holds across its training range",
                 "the performance of π_f continues to deteriorate as |b_φ| increases, while the multiview policies do "
                 "well throughout the training distribution (Sec. V-B, Fig. 9)", parts)
    f4 = Finding("F4", "Lift: little difference in T_m",
                 "in the Lift environment the multiview policy only provides a marginal benefit over a fixed-base "
                 "policy in a multiview environment (Sec. V-A)",
                 [view_part(index, t, "multiview", task_name(t), "π_m − π_f in T_m", EQUIVALENCE) for t in F4_TASKS])
    return [f.finish() for f in (f1, f2, f3, f4)]


def findings(records: list) -> list:
    """:class:`SuiteFindings` per suite with eval records of BC policies (π_m or π_f), in
    suite order; one with ``suite`` None and every finding NO_DATA when there is none."""
    suites = sorted({r["suite"] for r in records if r.get("kind", "eval") == "eval" and r.get("policy") in (PI_M, PI_F)})
    if not suites:
        return [SuiteFindings(None, suite_findings({}), 0)]
    out = []
    for suite in suites:
        mine = [r for r in records if r["suite"] == suite and r.get("kind", "eval") == "eval"]
        index = _index(mine)
        out.append(SuiteFindings(suite, suite_findings(index), len(mine), max(len(s) for s in index.values())))
    return out


__all__ = ["DELTA", "Z", "MIN_SEEDS", "FAR_ABS_YAW", "REPRODUCED", "NOT_REPRODUCED", "INCONCLUSIVE", "NO_DATA",
           "VERDICTS", "PAPER", "QUESTION", "QUESTION_WORDS", "mean_se", "interval", "Rule", "SUPERIORITY", "BOUNDED_LOSS", "EQUIVALENCE", "COMBINE_TEXT", "QUESTION_COMBINE_TEXT",
           "combine", "Part", "Finding", "SuiteFindings", "paired_difference", "view_part", "yaw_groups", "ood_part",
           "suite_findings", "findings"]
