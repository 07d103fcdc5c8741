"""A sampled run as the tuner makes it: :func:`pmctl.simulate_sampled` with the page's rig.

Shared by :mod:`pmctl.app.runs` (every sampled run of the page) and
:mod:`pmctl.app.failures` (which reruns a diverged one up to its failure).
"""

from __future__ import annotations

from ..sim.sampled import position_sensor, simulate_sampled

__all__ = ["SAMPLED_TOLERANCES", "sampled_response"]

#: Solver tolerances between samples of a sampled run (those of ``pmctl figures --only 12``).
SAMPLED_TOLERANCES = {"rtol": 1e-8, "atol": 1e-10}


def sampled_response(settings, loop, params, T=None):
    """The sampled run of ``loop``: :func:`pmctl.simulate_sampled` as the page calls it.

    Parameters
    ----------
    settings : ~pmctl.app.TunerSettings
        The settings (``Ts``, the sensor, the drive's ``drive_Ts``, ``T``).
    loop : control.InterconnectedSystem
        The loop of :func:`~pmctl.app.runs.build_loop`.
    params : dict
        The gains, as run-time parameters.
    T : float, optional
        Simulated time [s]; default ``settings.T``.

    Returns
    -------
    control.TimeResponseData
        The response.
    """
    sensor = (position_sensor(settings.sensor_resolution, settings.sensor_noise)
              if settings.has_sensor else None)
    inner = {"Ts_inner": settings.drive_Ts} if settings.drive_Ts > 0 else {}
    return simulate_sampled(loop, T=settings.T if T is None else T, Ts=settings.Ts,
                            sensor=sensor, params=params, **inner, **SAMPLED_TOLERANCES)
