"""Pictures for people: localization results (:mod:`oreos.plots.localization`)."""
