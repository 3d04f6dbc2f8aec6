"""The report: what ``mv-bench report`` makes from the run records of
:mod:`mv_bench.harness` (``write``: leaderboard.md, findings.md, the CSV files, plots and
index.html).

Its row model and statistics are ``model``, the paper's findings ``findings`` (written by
``findings_render``), the held-out-view scores and questions ``heldout`` (plotted by
``heldout_plot``), the tables and notes ``text``, the plots ``plots``, the HTML page
``page`` (checked by ``page_check``), the Markdown and HTML helpers ``markup``, and the
names, labels and colours every one of them shows ``vocabulary``.
"""
