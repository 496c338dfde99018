"""The trial loop: the one trial step (:func:`~ilc_opt.loop.step.trial_step`),
:func:`~ilc_opt.loop.runner.run_trials`, the divergence guard,
:class:`~ilc_opt.loop.history.History`, its records and its plots."""
