"""The benchmark harness: suites (``suite``), their jobs (``jobs``), the runner
(``runner``: local process pool or Ray, through ``backends``; one run per folder,
``lock``), evaluation (``evaluate``, its env workers ``envs``), run records (``records``),
scoring an outside policy (``score``) and re-making a results folder's records
(``verify``). The harness writes records; :mod:`mv_bench.report` reads them.
"""
