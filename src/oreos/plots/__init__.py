"""Pictures for people: localization results (:mod:`~oreos.plots.localization`, labels placed apart by
:mod:`~oreos.plots.labels`), maps
(:mod:`~oreos.plots.map`) and rerun recordings (:mod:`~oreos.plots.rerun_recording`).

A stage of its own above localization, so no lower stage pulls in matplotlib."""
