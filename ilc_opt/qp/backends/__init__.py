"""QP backends, one file each, each described by one :class:`~ilc_opt.qp.result.Backend`.

``piqp`` (the default of :func:`~ilc_opt.qp.solve.solve_qp`), ``osqp``,
``via_qpsolvers`` (Clarabel and any other qpsolvers backend) and ``stagewise``
(the constrained laws' own interior point on their stage-wise QP). The dispatch
table that gathers them is :data:`ilc_opt.qp.settings.BACKENDS`; a new backend
is one file here and its entry there.
"""
