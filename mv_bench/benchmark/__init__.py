"""The benchmark harness: suites (``suite``), their jobs (``jobs``), the runner
(``runner``: local process pool or Ray), evaluation (``evaluate``), run records
(``records``) and the report (``report``)."""
