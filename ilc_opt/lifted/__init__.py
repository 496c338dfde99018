"""The lifted view of a trial: the operator G (G·v, Gᵀ·w without the dense G), σ̄(G)
certification, LTV sweeps and the time index, and the Riccati core of norm-optimal ILC."""
