"""Storage: how oreos writes so that a user never loses data. The lowest stage, used by all.

Called *storage* rather than *outputs* because it also holds the checked reading of what oreos
wrote (JSON records, names, digests). Modules:

- :mod:`~oreos.storage.atomic`: a file or a folder appears whole or not at all (temp, fsync, rename);
- :mod:`~oreos.storage.outputs`: a user's ``--out``: refuse what oreos did not make, replace safely;
- :mod:`~oreos.storage.layouts`: which paths of an output oreos wrote (its marker's list, or its kind's layout);
- :mod:`~oreos.storage.cleanup`: removing exactly those, and the temp leftovers of dead runs;
- :mod:`~oreos.storage.validation`: checked JSON records (pydantic) and the one-line errors they give.
"""
