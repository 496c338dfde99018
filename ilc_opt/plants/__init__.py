"""Plants: the :class:`~ilc_opt.plants.base.Plant` base and :class:`~ilc_opt.plants.base.TrialData`,
the simulated, linear and perturbed plants, and python-control closed loops as plants."""
