"""Robustness evaluator: BOP19 results over light levels -> metrics, CIs, summaries, report.

Modules: ``metrics`` (error definitions, AUC conventions), ``vsd`` (BOP19 VSD on depth
images; its renders come from :mod:`lightlab.rendering.model_depth`), ``matching`` (BOP19 greedy
matching), ``stats`` (bootstrap, McNemar, Holm,
Cochran's Q, robustness summaries), ``api.evaluate`` (the entry point), ``report``
(JSON/CSV/Markdown/PNG), ``cli`` (``lightlab eval``), ``gt_results`` (GT-derived result files).
The BOP19 results-CSV reader is :mod:`lightlab.bop.results` (it is a BOP format).
"""
