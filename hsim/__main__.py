"""``python -m hsim``: the ``hsim`` command line (:func:`hsim_certify.cli.hsim.main`).

The one module of the library allowed to import the application (tests/test_layering.py): it is an
entry point, never imported by the library, so ``import hsim`` still loads nothing of certify or
hsim_certify.
"""
import sys

from hsim_certify.cli.hsim import main

if __name__ == "__main__":
    sys.exit(main())
