"""A child process of ``ilc-opt benchmark``: ``python -m ilc_opt.studies.benchmark SPEC``."""

import sys

from .cases import _child

if __name__ == "__main__":
    _child(sys.argv[1])
