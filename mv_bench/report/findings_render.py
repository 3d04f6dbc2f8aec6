"""``findings.md`` and the Findings section of ``index.html``, both from the one model of
:mod:`mv_bench.report.findings` (a list of :class:`~mv_bench.report.findings.SuiteFindings`).

The table of a finding has one row per part, its cells defined once (:func:`part_cells`)
and formatted for Markdown or HTML.
"""
from __future__ import annotations

from mv_bench.report import findings as FD
from mv_bench.report.markup import escape, html_table, md_cell, md_table
from mv_bench.report.vocabulary import SYMBOLS_HTML

TITLE = "Findings: does the paper's finding reproduce?"
PART_HEADER = ["Part", "Quantity", "Demos", "Seeds", "Per seed", "Episodes per seed", "Mean", "2 SE", "Mean ± 2 SE",
               "Verdict"]
#: the columns of PART_HEADER holding numbers (right-aligned in HTML)
NUMERIC = {2, 3, 5, 6, 7, 8}
INTRO = (f"Computed by mv-bench report from the eval records only, by the rules in docs/findings.md (\"Findings and "
         f"their verdict rules\"). F1, F2, F4: per BC seed s, π_m's success "
         f"rate minus π_f's (seed s) on the same episodes (same env seed, episode index and base yaw). F3: per seed, "
         f"a contrast of one policy's success over groups of yaw ranges. Then the mean ± 2 SE over seeds, with "
         f"SE = sd(ddof=1)/√n and δ = {FD.DELTA:.2f}. With few seeds, ±2 SE is narrower than a 95% interval. "
         f"\"no data\" is not a verdict: it means the records lack something the quantity needs. A suite with view "
         f"sets adds the held-out questions H1 and H2 (ours, not the paper's): per seed, a view set's "
         f"success between (H1) or beyond (H2) its training yaws minus π_m's, by the bounded-loss rule; they read "
         f"holds / does not hold / inconclusive.")
CSS = """
.verdict{font-weight:600;padding:0 .35rem;border-radius:3px;white-space:nowrap}
.v-reproduced{background:#d3f0d8;color:#0b5d1e}.v-not-reproduced{background:#f8d7da;color:#842029}
.v-inconclusive{background:#fff3cd;color:#664d03}.v-no-data{background:#e9ecef;color:#495057}
.finding{margin:1rem 0 1.4rem}.finding h4{margin:.2rem 0}.undecided{font-weight:600}
"""


def _num(value, digits=3, sign=True) -> str:
    if value is None:
        return "n/a"
    return f"{value:+.{digits}f}" if sign else f"{value:.{digits}f}"


def _episodes_text(episodes: list) -> str:
    if not episodes:
        return "—"
    return str(episodes[0]) if len(set(episodes)) == 1 else ", ".join(str(n) for n in episodes)


def verdict_text(verdict: str, source: str = FD.PAPER) -> str:
    """A verdict as it reads for a finding of ``source`` (a question's: holds / does not hold)."""
    return FD.QUESTION_WORDS.get(verdict, verdict) if source == FD.QUESTION else verdict


def worded(text: str, source: str = FD.PAPER) -> str:
    """A rule's text with the verdicts worded for ``source``."""
    if source != FD.QUESTION:
        return text
    placeholder = "\0"
    text = text.replace(FD.NOT_REPRODUCED, placeholder)
    return text.replace(FD.REPRODUCED, FD.QUESTION_WORDS[FD.REPRODUCED]).replace(
        placeholder, FD.QUESTION_WORDS[FD.NOT_REPRODUCED])


def part_cells(part: FD.Part, source: str = FD.PAPER) -> list:
    """One part's plain-text cells after :data:`PART_HEADER` (``source``: its finding's)."""
    per_seed = ", ".join(f"s{s} {_num(v)}" for s, v in zip(part.seeds, part.values)) or "—"
    two_se = None if part.se is None else FD.Z * part.se
    ci = "n/a" if part.lo is None else f"[{_num(part.lo)}, {_num(part.hi)}]"
    return [part.label, part.quantity, "—" if part.demos is None else str(part.demos), str(len(part.values)),
            per_seed, _episodes_text(part.episodes), _num(part.mean), _num(two_se, sign=False), ci,
            verdict_text(part.verdict, source)]


def combine_text(source: str = FD.PAPER) -> str:
    """How a finding of ``source`` combines its parts' verdicts, in one line."""
    return FD.QUESTION_COMBINE_TEXT if source == FD.QUESTION else FD.COMBINE_TEXT


def rule_lines(finding: FD.Finding) -> list:
    """The distinct rules of a finding's parts, one line each: (rule kind, text worded for
    the finding's source)."""
    seen = []
    for p in finding.parts:
        line = (p.rule.kind, worded(p.rule.text, finding.source))
        if line not in seen:
            seen.append(line)
    return seen


def notes(finding: FD.Finding) -> list:
    """(part label, note) for every note of the finding's parts."""
    return [(p.label, n) for p in finding.parts for n in p.notes]


def summary_lines(model: list) -> list:
    """One line per (suite, finding): its verdict and its parts' (for the command's output)."""
    lines = []
    for sf in model:
        where = f"[{sf.suite}] " if sf.suite is not None else ""
        for f in sf.findings:
            parts = ", ".join(f"{p.label}: {verdict_text(p.verdict, f.source)}" for p in f.parts)
            lines.append(f"{where}{f.key} {f.title}: {verdict_text(f.verdict, f.source)} ({parts})")
    return lines


# --------------------------------------------------------------------------- Markdown


_NO_SUITE = "No suite with records of BC policies (π_m, π_f): every finding has no data"


def _suite_heading(sf: FD.SuiteFindings, name=str) -> str:
    """The heading of a suite's findings; ``name`` formats the suite's name."""
    if sf.suite is None:
        return _NO_SUITE
    return f"Suite {name(sf.suite)} ({sf.records} eval record{'s' if sf.records != 1 else ''})"


def markdown(model: list) -> str:
    """``findings.md``."""
    out = [f"# {TITLE}", "", INTRO, ""]
    for sf in model:
        out += [f"## {_suite_heading(sf)}", "",
                md_table(["Finding", "Verdict"], [[f"{f.key}: {f.title}", verdict_text(f.verdict, f.source)]
                                                  for f in sf.findings]), ""]
        for f in sf.findings:
            out += [f"### {f.key}: {f.title}: **{verdict_text(f.verdict, f.source)}**", "", f"{f.source}: {f.claim}.",
                    ""]
            out += [f"- Rule ({kind.replace('_', ' ')}): {text}." for kind, text in rule_lines(f)]
            if len(f.parts) > 1:
                out.append(f"- The finding: {combine_text(f.source)}.")
            out += ["", md_table(PART_HEADER, [part_cells(p, f.source) for p in f.parts]), ""]
            found = notes(f)
            if found:
                out += ["Notes:", ""] + [f"- {label}: {md_cell(n)}" for label, n in found] + [""]
    return "\n".join(out).rstrip("\n") + "\n"


# --------------------------------------------------------------------------- HTML

def _h(text) -> str:
    """Escaped text with the paper's symbols subscripted."""
    out = escape(text)
    for plain, marked in SYMBOLS_HTML:
        out = out.replace(plain, marked)
    return out


def verdict_html(verdict: str, source: str = FD.PAPER) -> str:
    """A verdict's badge: coloured by the verdict, worded for ``source``."""
    return f'<span class="verdict v-{verdict.replace(" ", "-")}">{_h(verdict_text(verdict, source))}</span>'


def _suite_html(sf: FD.SuiteFindings) -> str:
    """One suite's findings: its heading, the summary table and each finding's table."""
    heading = _h(_NO_SUITE) if sf.suite is None else _suite_heading(sf, escape)
    out = [f"<h3>{heading}</h3>",
           html_table(["Finding", "Verdict"], [[_h(f"{f.key}: {f.title}"), verdict_html(f.verdict, f.source)]
                                               for f in sf.findings])]
    for f in sf.findings:
        rules = "".join(f"<li>Rule ({_h(kind.replace('_', ' '))}): {_h(text)}.</li>" for kind, text in rule_lines(f))
        if len(f.parts) > 1:
            rules += f"<li>The finding: {_h(combine_text(f.source))}.</li>"
        rows = []
        for p in f.parts:
            cells = [_h(c) for c in part_cells(p, f.source)]
            cells[-1] = verdict_html(p.verdict, f.source)
            rows.append(cells)
        found = notes(f)
        note_html = ("<ul class=\"note\">" + "".join(f"<li>{_h(label)}: {_h(n)}</li>" for label, n in found)
                     + "</ul>") if found else ""
        out.append(f'<div class="finding"><h4>{_h(f.key)}: {_h(f.title)} {verdict_html(f.verdict, f.source)}</h4>'
                   f'<p class="note">{_h(f.source)}: {_h(f.claim)}.</p><ul class="note">{rules}</ul>'
                   f"{html_table([_h(h) for h in PART_HEADER], rows, NUMERIC)}{note_html}</div>")
    return "\n".join(out)


def undecidable_text(sf: FD.SuiteFindings) -> str:
    """The one line that stands for the findings of a suite whose records cannot reach a
    verdict (:attr:`~mv_bench.report.findings.SuiteFindings.decidable` false)."""
    if sf.suite is None:
        return f"{_NO_SUITE}."
    counts = {}
    for f in sf.findings:
        counts[verdict_text(f.verdict, f.source)] = counts.get(verdict_text(f.verdict, f.source), 0) + 1
    tally = ", ".join(f"{n} {v}" for v, n in counts.items())
    return (f"Suite {sf.suite}: no verdict is possible with {sf.seeds} seed{'s' if sf.seeds != 1 else ''} per "
            f"condition (a verdict needs at least {FD.MIN_SEEDS} seeds per policy); its {len(sf.findings)} "
            f"findings read {tally}.")


def _folded(summary: str, body: str) -> str:
    return f"<details><summary>{summary}</summary>{body}</details>"


def section_html(model: list) -> str:
    """The body of the page's Findings section (after its ``<h2>``). A suite whose records
    cannot reach a verdict shows one line (:func:`undecidable_text`), its tables folded
    away in a ``<details>``; when no suite can, the introduction is folded away too."""
    intro = f'<p class="note">{_h(INTRO)} File: <a href="findings.md">findings.md</a>.</p>'
    blocks = [(sf, _suite_html(sf)) for sf in model]
    if not any(sf.decidable for sf in model):
        lines = "".join(f'<p class="undecided">{_h(undecidable_text(sf))}</p>' for sf in model)
        return lines + _folded("The findings' tables and rules", intro + "\n".join(b for _, b in blocks))
    return "\n".join([intro] + [b if sf.decidable else f'<p class="undecided">{_h(undecidable_text(sf))}</p>'
                                 + _folded(f"Suite {escape(sf.suite)}: the tables", b) for sf, b in blocks])


__all__ = ["TITLE", "PART_HEADER", "INTRO", "CSS", "verdict_text", "worded", "combine_text", "part_cells", "rule_lines", "notes", "summary_lines", "markdown",
           "verdict_html", "undecidable_text", "section_html"]
