"""Constraints: :class:`~ilc_opt.constraints.bounds.Bounds` (the one constraint value), signal
constraints, their rows in a trial's QP and their measurement on a trial."""
