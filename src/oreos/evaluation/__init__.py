"""Evaluation: what the numbers in ``docs/`` are made by, over every stage below it.

- the paper's protocols and modern metrics: :mod:`~oreos.evaluation.protocols`,
  :mod:`~oreos.evaluation.metrics`, :mod:`~oreos.evaluation.report`, :mod:`~oreos.evaluation.plots`;
- the learning benchmark (``oreos benchmark``): :mod:`~oreos.evaluation.benchmark_worlds` (which worlds),
  :mod:`~oreos.evaluation.damage` (the query conditions), :mod:`~oreos.evaluation.benchmark` and
  :mod:`~oreos.evaluation.benchmark_run` (retrieval and verified localization),
  :mod:`~oreos.evaluation.benchmark_pose`, :mod:`~oreos.evaluation.benchmark_real` (real frames),
  :mod:`~oreos.evaluation.benchmark_report` and :mod:`~oreos.evaluation.pages` (the pages);
- a localization against its ground truth (``oreos localize --gt``): :mod:`~oreos.evaluation.truth`;
- realism and calibration of the simulator: :mod:`~oreos.evaluation.realism`, :mod:`~oreos.evaluation.rig`,
  :mod:`~oreos.evaluation.loop_closure`.
"""
