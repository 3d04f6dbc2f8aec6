"""The benchmark harness: suites (``suite``), the policies they train (``policies``),
their jobs (``jobs``), the runner
(``runner``: local process pool or Ray, through ``backends``; one run per folder,
``lock``), evaluation (``evaluate``, its env workers ``envs``), run records (``records``),
scoring an outside policy (``score``), re-making a results folder's records
(``verify``) and the check of an install (``check``).

The harness writes records; :mod:`mv_bench.report` reads them. A job process is an entry
point: it adapts robomimic (:func:`mv_bench.harness.jobs.prepare_process`) before it
trains or evaluates.
"""
