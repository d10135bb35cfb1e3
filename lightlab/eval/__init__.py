"""Robustness evaluator: BOP19 results over light levels -> metrics, CIs, summaries, report.

Modules: ``metrics`` (error definitions, AUC conventions), ``matching`` (BOP19 greedy
matching), ``results`` (CSV reader/validator), ``stats`` (bootstrap, McNemar, Holm,
Cochran's Q, robustness summaries), ``api.evaluate`` (the entry point), ``report``
(JSON/CSV/Markdown/PNG), ``cli`` (``lightlab eval``), ``synthetic`` and ``gt_results``
(test datasets and GT-derived result files).
"""
