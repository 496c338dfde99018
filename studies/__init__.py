"""Studies that compare update laws and write tables and figures (``ilc_opt.studies``)."""
