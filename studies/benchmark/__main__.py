"""A benchmark case in its own process: ``python -m ilc_opt.studies.benchmark SPEC``."""

import sys

from .cases import child

if __name__ == "__main__":
    child(sys.argv[1])
