"""Library logging: oreos modules log through ``logging.getLogger(__name__)``."""

from __future__ import annotations

import logging

logging.getLogger("oreos").addHandler(logging.NullHandler())


def get_logger(name: str) -> logging.Logger:
    return logging.getLogger(name)
