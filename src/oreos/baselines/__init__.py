"""Baselines: the methods a learned descriptor is measured against, behind one interface.

Handcrafted ones (:mod:`~oreos.baselines.scancontext`, :mod:`~oreos.baselines.fpfh` with RANSAC, an
optional extra) and network ones (:mod:`~oreos.baselines.deep`: LocNet, LocNet++, the faithful OREOS
and oreos-eq as *methods*), all a :class:`~oreos.baselines.base.Method` made by
:func:`~oreos.baselines.factory.make_method`. A stage of its own above :mod:`oreos.models`, so the
localizer never depends on a baseline; :mod:`oreos.evaluation` runs them side by side.
"""
