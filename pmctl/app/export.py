"""The tuner's settings as a Python script that rebuilds and simulates the same loop.

The script calls the public functions that :func:`~pmctl.app.runs.build_loop` and
:func:`~pmctl.app.runs.run_settings` call, with the settings' values written out
exactly (``repr`` of each float), so that running it prints the metrics the page shows,
in the page's units and digits. The tests execute it and compare.
"""

from __future__ import annotations

from ..model.coefficients import TABLE1
from .runs import DRIVE_NOMINAL_X, METRIC_DISPLAY, SAMPLED_TOLERANCES, drive_values
from .settings import STATIC_RATIO

__all__ = ["python_snippet"]

_FRICTION_CALLS = {"coulomb": "friction", "stribeck": "stribeck_friction",
                   "lugre": "lugre_friction"}


def _coeffs(text):
    return repr(text) if text in TABLE1 else f"pmctl.load_coefficients({text!r})"


def python_snippet(settings):
    """A self-contained Python script that rebuilds and simulates the loop of ``settings``.

    Parameters
    ----------
    settings : ~pmctl.app.TunerSettings
        The page's settings.

    Returns
    -------
    str
        Python source: imports, the loop built with :func:`pmctl.controller_blocks`
        and :func:`pmctl.closed_loop`, the gains as ``params``, the run and lines
        printing :func:`pmctl.metrics` as the page's table shows them (4 significant
        digits, in mm, mm s, mm^2 s, kPa, s); it defines ``loop``, ``params`` and
        ``resp``.

    Examples
    --------
    >>> from pmctl.app import TunerSettings, python_snippet
    >>> code = python_snippet(TunerSettings(T=0.5, gains={"pbc.eta_gain": 500.0}))
    >>> namespace = {}
    >>> exec(code, namespace)                                  # doctest: +ELLIPSIS
    RMS error: ... mm
    ...
    >>> namespace["params"]
    {'pbc.eta_gain': 500.0}
    """
    s = settings.check()
    lines = ['"""Rebuild and simulate the loop set up in the pmctl tuner."""', "",
             "import pmctl"]
    if s.sampled:
        lines.append("from pmctl.sim.sampled import position_sensor, simulate_sampled")
    lines += ["", f"model = {_coeffs(s.controller_model)}          # the controller's "
              "coefficient set",
              f"plant = {_coeffs(s.plant)}          # the simulated muscle's",
              f"controller, observer = pmctl.controller_blocks({s.controller!r}, model, "
              f"M={s.controller_mass!r})   # the controller's nominal mass [kg]"]
    call = _FRICTION_CALLS[s.friction]
    if s.friction == "coulomb":
        friction = f"pmctl.{call}({s.coulomb!r}, {s.viscous!r})"
    else:
        friction = (f"pmctl.{call}({s.coulomb!r}, {STATIC_RATIO * s.coulomb!r}, "
                    f"{s.viscous!r})")
    if s.drive:
        d = drive_values(s)
        lines += [
            f"# the pneumatic drive: a {60000 * s.drive_flow:.4g} l/min proportional valve, the "
            "muscle's chamber, the inner pressure loop",
            f"C = {d['C']!r}          # the valve's sonic conductance [m^3/(s Pa)], ISO 6358",
            f"P_supply = {d['P_supply']!r}          # supply gauge pressure [Pa]",
            "drive = pmctl.pneumatic_drive(",
            "    valve=pmctl.proportional_valve(C=C, P_supply=P_supply),",
            f"    chamber=pmctl.muscle_chamber(V0={d['V0']!r}),",
            f"    controller=pmctl.pressure_controller({d['kp']!r}, {d['ki']!r}, C=C, "
            "P_supply=P_supply,",
            f"                                         V={d['V']!r}),   # V at "
            f"{1e3 * DRIVE_NOMINAL_X:g} mm",
            ")",
        ]
    lines += [
        "loop = pmctl.closed_loop(",
        "    controller,",
        "    observer=observer,",
        f"    plant=pmctl.muscle_plant(plant, M={s.mass!r}),",
        f"    disturbance={friction},",
        f"    reference=pmctl.reference(amplitude={s.amplitude!r}, offset={s.offset!r}),",
    ]
    if s.valve_tau > 0:
        lines.append(f"    valve=pmctl.pressure_valve({s.valve_tau!r}),")
    if s.drive:
        lines.append("    pneumatics=drive,")
    lines += [")", "params = {" + ", ".join(f"{k!r}: {float(v)!r}" for k, v in
                                            s.gains.items()) + "}"]
    if s.sampled:
        sensor = (f"position_sensor({s.sensor_resolution!r}, {s.sensor_noise!r})"
                  if s.has_sensor else "None")
        tolerances = ", ".join(f"{k}={v!r}" for k, v in SAMPLED_TOLERANCES.items())
        if s.drive_Ts > 0:
            tolerances = f"Ts_inner={s.drive_Ts!r}, {tolerances}"
        lines += [f"resp = simulate_sampled(loop, T={s.T!r}, Ts={s.Ts!r}, sensor={sensor}, "
                  "params=params,", f"                        {tolerances})"]
    else:
        lines.append(f"resp = pmctl.simulate(loop, T={s.T!r}, params=params)")
    lines += ["", "# the metrics as the page shows them: (label, factor from SI, unit)",
              "METRICS = {"]
    lines += [f"    {key!r}: {entry!r}," for key, entry in METRIC_DISPLAY.items()]
    lines += ["}", "for key, value in pmctl.metrics(resp).items():",
              "    if key in METRICS:",
              "        label, factor, unit = METRICS[key]",
              '        print(f"{label}: {factor * value:.4g} {unit}")']
    return "\n".join(lines) + "\n"
