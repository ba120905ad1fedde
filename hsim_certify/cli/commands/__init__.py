"""Sub-commands of ``certify``: one module per group, each with ``register(subparsers)``.

Helpers shared by the command modules live in :mod:`hsim_certify.cli.commands._common`.
"""
