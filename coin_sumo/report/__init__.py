"""The report: tables, statistics and figures from a results store (docs/report.md).

It reads only the store's files (``data.py``) and writes ``STORE/report/`` (``build.py``); the
command ``coin-bench report`` is defined in ``coin_sumo/cli.py``.
"""
