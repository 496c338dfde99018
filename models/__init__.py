"""Concrete plants built on the generic toolkit (installed as ``ilc_opt.models``)."""
