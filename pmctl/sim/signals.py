"""Reading one signal of a response by its label."""

from __future__ import annotations

import numpy as np

__all__ = ["signal"]


def signal(resp, name):
    """One signal of a response by label: an output, else a state, else an input.

    Parameters
    ----------
    resp : control.TimeResponseData
        Result of :func:`~pmctl.simulate` or ``control.input_output_response``.
    name : str
        Signal label (``"x"``, ``"e"``, ``"plant_v"``, ...).

    Returns
    -------
    numpy.ndarray
        The signal at ``resp.time``, in the unit of that signal.

    Examples
    --------
    >>> from pmctl import closed_loop, signal, simulate
    >>> resp = simulate(closed_loop("pbcndo"), T=0.1)
    >>> signal(resp, "x_ref").shape
    (11,)
    """
    for kind in ("output", "state", "input"):
        labels = getattr(resp, f"{kind}_labels") or []
        if name in labels:
            return np.atleast_2d(getattr(resp, f"{kind}s"))[list(labels).index(name)]
    raise ValueError(f"response has no signal {name!r}; outputs are {resp.output_labels}")
