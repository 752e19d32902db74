"""The shipped weights (``<arch>.safetensors`` with its ``<arch>.json``: lineage, config, normalisation).

Data, not code; read by :func:`oreos.models.weights.load_default`. Part of the models stage.
"""
