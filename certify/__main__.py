"""``python -m certify``: the ``certify`` command line (:func:`hsim_certify.cli.certify.main`).

The one module of the library allowed to import the application (tests/test_layering.py): it is an
entry point, never imported by the library, so ``import certify`` still loads nothing of
hsim_certify.
"""
import sys

from hsim_certify.cli.certify import main

if __name__ == "__main__":
    sys.exit(main())
