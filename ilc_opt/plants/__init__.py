"""Plants: the :class:`~ilc_opt.plants.base.Plant` base (every trait read of a plant, with its
default), :class:`~ilc_opt.plants.base.TrialData`, :func:`~ilc_opt.plants.adapter.as_plant`, the
simulated, linear and perturbed plants, and python-control closed loops as plants."""
