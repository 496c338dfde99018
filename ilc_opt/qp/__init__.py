"""The trial QP: :func:`~ilc_opt.qp.solve.solve_qp`, :class:`~ilc_opt.qp.result.QPResult`,
the backends' settings, the stage form and the predictions the QP is posed on;
``backends/`` holds one file per backend."""
