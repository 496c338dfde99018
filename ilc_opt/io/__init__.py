"""Files: signals as CSV (:mod:`~ilc_opt.io.csv`) and crash-safe writes and bounded reads
(:mod:`~ilc_opt.io.atomic`).

Nothing is imported here, so :mod:`ilc_opt.io.atomic` stays free of NumPy.
"""
