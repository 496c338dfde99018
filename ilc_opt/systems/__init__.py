"""Systems: the CasADi :class:`~ilc_opt.systems.model.Model` (exact Jacobians), the
:class:`~ilc_opt.systems.linear.LinearModel` (LTI/LTV, ZOH, Markov parameters, relative degrees),
python-control in and out, PID and closed loops, and the chunked state sweeps they simulate with."""
