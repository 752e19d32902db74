"""Evaluation: what the numbers in ``docs/`` are made by, over every stage below it.

- the paper's protocols and modern metrics: :mod:`~oreos.evaluation.protocols`,
  :mod:`~oreos.evaluation.metrics`, :mod:`~oreos.evaluation.report`, :mod:`~oreos.evaluation.plots`;
- the learning benchmark (``oreos benchmark``): :mod:`~oreos.evaluation.benchmark_worlds` (which worlds),
  :mod:`~oreos.evaluation.damage` (the query conditions), :mod:`~oreos.evaluation.benchmark` and
  :mod:`~oreos.evaluation.benchmark_run` (retrieval and verified localization),
  :mod:`~oreos.evaluation.benchmark_pose`, :mod:`~oreos.evaluation.benchmark_real` (real frames),
  :mod:`~oreos.evaluation.benchmark_report` and :mod:`~oreos.evaluation.pages` (the pages);
- a localization against its ground truth (``oreos localize --gt``): :mod:`~oreos.evaluation.truth`;
- the paper's experiments (``oreos benchmark --mode paper*``, ``docs/paper.md``):
  :mod:`~oreos.evaluation.paper_spec` (worlds, sizes, the paper's numbers), :mod:`~oreos.evaluation.paper_run`,
  :mod:`~oreos.evaluation.paper_claims` (the verdicts), :mod:`~oreos.evaluation.paper_page`,
  :mod:`~oreos.evaluation.reranked` (a model ranked as the localizer ranks) and
  :mod:`~oreos.evaluation.demo_protocol` (what ``oreos demo`` counts, beside the protocol);
- realism and calibration of the simulator: :mod:`~oreos.evaluation.realism`, :mod:`~oreos.evaluation.rig`,
  :mod:`~oreos.evaluation.loop_closure`.
"""
