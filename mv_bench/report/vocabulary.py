"""The display vocabulary: what the report calls the benchmark's policies, views and tasks,
and the colours its plots draw them in. Every table, finding, page and plot takes its
names from here.

The two BC policies of a suite are π_m (trained in the multiview env, policy
``bc_multiview``) and π_f (trained in the fixed-base env, ``bc_fixed``); the two envs are
T_m (``multiview``) and T_f (``fixed``). A suite's policies of another architecture
(suite key ``policies``, :mod:`mv_bench.harness.policies`) are named after theirs:
``bc_rnn_multiview`` is "π_m (BC-RNN)"; π_m and π_f alone are the paper's BC, and the
findings compare those. Each name comes in plain text (Markdown, CSV, findings), HTML
(the page) and matplotlib's TeX (the plots). A name without an entry (an outside
policy, a view set, a task of its own) is shown as it is.
"""
from __future__ import annotations

#: the policies the paper compares, as the harness names them (``suite.policy_name``)
PI_M, PI_F = "bc_multiview", "bc_fixed"
#: the two envs, as the records name them (``eval_view``, ``train_view``)
MULTIVIEW, FIXED = "multiview", "fixed"

POLICY_NAMES = {PI_M: "π_m", PI_F: "π_f"}
POLICY_HTML = {PI_M: "π<sub>m</sub>", PI_F: "π<sub>f</sub>"}
POLICY_TEX = {PI_M: r"$\pi_m$", PI_F: r"$\pi_f$"}

#: the policy architectures other than the paper's BC (``bc``), by their suite names
ARCHITECTURES = {"bc_rnn": "BC-RNN"}
#: {policy: (architecture, training view)} of their π_m and π_f (``bc_rnn_multiview``, ...)
POLICY_VARIANTS = {f"{arch}_{base[3:]}": (arch, base[3:]) for arch in ARCHITECTURES for base in (PI_M, PI_F)}
for _names in (POLICY_NAMES, POLICY_HTML, POLICY_TEX):
    _names.update({p: f"{_names['bc_' + view]} ({ARCHITECTURES[arch]})" for p, (arch, view) in POLICY_VARIANTS.items()})

VIEW_NAMES = {MULTIVIEW: "T_m", FIXED: "T_f"}
VIEW_HTML = {MULTIVIEW: "T<sub>m</sub>", FIXED: "T<sub>f</sub>"}
VIEW_TEX = {MULTIVIEW: r"$\mathcal{T}_m$", FIXED: r"$\mathcal{T}_f$"}

#: the paper's task names
TASK_NAMES = {"door": "Door", "pick_and_insert": "PickAndInsert", "lift": "Lift", "stack": "Stack",
              "drawer": "Drawer"}

#: the paper's symbols in plain text and their HTML: the names above and the base yaw b_φ
SYMBOLS_HTML = (*((POLICY_NAMES[p], POLICY_HTML[p]) for p in (PI_M, PI_F)),
                *((VIEW_NAMES[v], VIEW_HTML[v]) for v in (MULTIVIEW, FIXED)),
                ("b_φ", "b<sub>φ</sub>"))

#: plot colours: π_m and π_f, the other policies in turn, and the reference curve (π_m's)
#: drawn behind each held-out-view panel
POLICY_COLOURS = {PI_M: "tab:blue", PI_F: "tab:orange"}
OTHER_COLOURS = ("tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
REFERENCE_COLOUR = "0.6"


def policy_name(policy: str) -> str:
    """A policy's plain name: π_m / π_f for a suite's BC policies, "π_m (BC-RNN)" for
    another architecture's, else its own name."""
    return POLICY_NAMES.get(policy, policy)


def view_name(view: str) -> str:
    """An env's plain name: T_m / T_f, else the view's own name."""
    return VIEW_NAMES.get(view, view)


def task_name(task: str) -> str:
    """A task's name in the paper (Door, PickAndInsert, ...), else its own name."""
    return TASK_NAMES.get(task, task)


def other_colour(policy: str, others: list) -> str:
    """The colour of ``policy``, one of the policies ``others`` that are neither π_m nor π_f."""
    return OTHER_COLOURS[others.index(policy) % len(OTHER_COLOURS)]


__all__ = ["PI_M", "PI_F", "MULTIVIEW", "FIXED", "ARCHITECTURES", "POLICY_VARIANTS", "POLICY_NAMES", "POLICY_HTML", "POLICY_TEX", "VIEW_NAMES",
           "VIEW_HTML", "VIEW_TEX", "TASK_NAMES", "SYMBOLS_HTML", "POLICY_COLOURS", "OTHER_COLOURS",
           "REFERENCE_COLOUR", "policy_name", "view_name", "task_name", "other_colour"]
