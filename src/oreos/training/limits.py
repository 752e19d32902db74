"""The bounds of every training config value, in a module that imports nothing.

:mod:`oreos.training.config` validates with them; the CLI declares ``train``'s options with the same
numbers without importing pydantic or the YAML loader at start-up (``oreos localize`` pays for every
command's module).
"""

SEED_END = 2**32
"""Seeds are ``0 <= seed < SEED_END``."""
MAX_THREADS = 256
MAX_BATCH_SIZE = 1024
MAX_EPOCHS = 10_000
MAX_STEPS = 1_000_000
MAX_VAL_QUERIES = 100_000
MAX_DESCRIPTOR_DIM = 4096
MAX_LOSS_WEIGHT = 100.0
MAX_LR = 1.0
MAX_PLACE_RADIUS_M = 100.0
MAX_DISTANCE_M = 1000.0
