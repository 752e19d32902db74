"""The ``oreos`` command: one module a command (:mod:`~oreos.cli.main` puts them together).

The top stage: it parses options, calls the library, and is the only code that prints. Shared options
and the one-line ``error:`` handling are in :mod:`~oreos.cli.common`.
"""
