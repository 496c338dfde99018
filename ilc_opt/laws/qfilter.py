"""The robustness filter Q: a zero-phase low-pass applied to any law's next input."""

from __future__ import annotations

import numpy as np

from ilc_opt._checks import positive_float, positive_int
from ilc_opt.errors import ParameterError
from ilc_opt.laws.base import UpdateLaw, UpdateResult
from ilc_opt.laws.wrapper import LawWrapper

__all__ = ["ButterworthQ", "QFiltered"]


class ButterworthQ:
    """The zero-phase Butterworth low-pass ``Q`` of :class:`QFiltered` and :class:`FilterILC`.

    A Butterworth low-pass of the given order run forwards and backwards over
    the trial (``scipy.signal.filtfilt``, its default odd-extension padding
    of ``3 max(len(a), len(b))`` samples at both ends), so it adds no phase
    lag; its magnitude response is that of the filter squared,
    ``|H(e^{jω})|²``.

    Parameters
    ----------
    cutoff : float
        Cutoff frequency in Hz, below the Nyquist frequency ``1/(2 dt)``.
    dt : float
        Sample time, s.
    order : int
        Butterworth order (per pass).
    """

    def __init__(self, cutoff: float, dt: float, order: int = 2) -> None:
        self.dt = positive_float(dt, "dt")
        self.cutoff = positive_float(cutoff, "cutoff")
        nyquist = 0.5 / self.dt
        if self.cutoff >= nyquist:
            raise ParameterError(
                f"cutoff: expected below the Nyquist frequency {nyquist:g} Hz, got {cutoff:g}"
            )
        self.order = positive_int(order, "order")
        import scipy.signal  # only here: importing it costs most of a second

        self._b, self._a = scipy.signal.butter(self.order, self.cutoff / nyquist)

    def __repr__(self) -> str:
        return f"ButterworthQ(cutoff={self.cutoff:g}, dt={self.dt:g}, order={self.order})"

    def filter(self, u: np.ndarray) -> np.ndarray:
        """``Q u``: the zero-phase low-pass along time of a signal ``(channels, N)``.

        Parameters
        ----------
        u : ndarray, shape (channels, N)
            The signal; trials shorter than the filter's padding are refused.
        """
        pad = 3 * max(len(self._a), len(self._b))
        if u.shape[1] <= pad:
            raise ParameterError(
                f"Q filter: trials of {u.shape[1]} samples are too short for an order "
                f"{self.order} filtfilt (more than {pad} needed)"
            )
        import scipy.signal

        return scipy.signal.filtfilt(self._b, self._a, u, axis=1)

    def response(self, omega: np.ndarray) -> np.ndarray:
        """``|H(e^{jω})|²``, the magnitude of the forward-backward filter, ``(n,)``.

        Parameters
        ----------
        omega : ndarray, shape (n,)
            Normalised frequencies, rad/sample.
        """
        import scipy.signal

        return np.abs(scipy.signal.freqz(self._b, self._a, worN=omega)[1]) ** 2


class QFiltered(LawWrapper):
    """``u_{k+1} = Q(L(u_k, e_k))``: any law followed by a zero-phase low-pass ``Q``.

    ``Q`` is a Butterworth low-pass of the given order run forwards and
    backwards over the trial (``scipy.signal.filtfilt``), so it adds no phase
    lag; its magnitude response is that of the filter squared. Components of
    the input above the cutoff, which the model usually predicts worst and
    measurement noise excites most, are then not learned, at the price of
    a tracking error that no longer converges to zero above the cutoff (the
    classic robustness/performance trade of Q-filtered ILC, e.g. Bristow,
    Tharayil & Alleyne, IEEE Control Systems Magazine 26(3), 2006).

    The wrapped law's model, hooks (``check_initial``, ``check_plant``) and
    traits are the filtered law's (:class:`~ilc_opt.LawWrapper`).

    Each :meth:`~ilc_opt.Law.update`: the inner law's update (given the probes, if it
    runs any), its next input filtered.

    ``info["unfiltered"]`` is the inner law's input; no predicted error (the model's
    prediction was for the unfiltered input).

    Parameters
    ----------
    law : UpdateLaw
        The law whose next input is filtered.
    cutoff, dt, order : float, float, int
        The filter (:class:`ButterworthQ`): cutoff in Hz below ``1/(2 dt)``,
        sample time in s, Butterworth order per pass.
    """

    def __init__(self, law: UpdateLaw, cutoff: float, dt: float, order: int = 2) -> None:
        super().__init__(law)
        self.q = ButterworthQ(cutoff, dt, order)
        self.dt, self.cutoff, self.order = self.q.dt, self.q.cutoff, self.q.order
        self.name = f"{self._inner.name}_q"

    def filter(self, u: np.ndarray) -> np.ndarray:
        """``Q u`` (:meth:`ButterworthQ.filter`).

        Parameters
        ----------
        u : ndarray, shape (channels, N)
            The signal; trials shorter than the filter's padding are refused.
        """
        return self.q.filter(u)

    def _update(self, u, e, y, signals, probes=None) -> UpdateResult:
        """The inner law's update (given the probes, if it runs any), its next input filtered."""
        extra = {} if probes is None else {"probes": probes}
        res = self._inner.update(u, e, y=y, signals=signals, **extra)
        info = {**res.info, "unfiltered": res.u}
        return UpdateResult(
            u=self.filter(np.asarray(res.u, dtype=float)),
            beta=res.beta,
            predicted_error_norm=None,  # the model's prediction was for the unfiltered input
            status=res.status,
            info=info,
        )
