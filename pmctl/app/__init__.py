"""Tune by looking: an interactive tuner for pmctl's loops, in the browser or a notebook.

``pmctl app`` serves it (``pip install "pmctl[app]"`` for Panel);
:func:`tuner` shows the same page inline in a notebook. Pick a controller (any of
:data:`pmctl.CONTROLLERS`), the muscle's and the controller's coefficient sets, the
mass, the friction model and level, the reference and the rig (valve lag or a
pneumatic drive, sample period, position sensor); move the sliders of the controller's
design gains and watch x against x_ref, the error, the pressure (and a drive's spool
command) and the disturbance estimate follow, with the metrics of :func:`pmctl.metrics`.
Every slider has a number field beside it that refuses a value outside the block's bound;
the controller's model (coefficient set, mass) can differ from the plant. A failed run says
why and what to change (:mod:`pmctl.app.failures`). Pin a run as a baseline to compare
against; export the controller as C code or an FMU (:mod:`pmctl.app.deploy`, through
:mod:`pmctl.codegen`), the settings as a Python script that rebuilds the loop, or as JSON.

The page's logic is plain Python, usable and tested without a browser:
:class:`TunerSettings` (every choice), :func:`gain_sliders` (a controller's gains with
their units, ranges and scales), :func:`build_loop` and :func:`run_settings` (the
loop and one run of it), :class:`Runner` (debounced background runs) and
:func:`python_snippet` (the export). Only :func:`tuner` and ``pmctl app`` need Panel.
"""

from __future__ import annotations

from ..model.coefficients import TABLE1
from .export import python_snippet
from .runs import Runner, TunerRun, build_loop, run_settings
from .settings import GainSlider, TunerSettings, gain_sliders, slider_range

__all__ = ["GainSlider", "Runner", "TunerPage", "TunerRun", "TunerSettings", "build_loop",
           "gain_sliders", "python_snippet", "run_settings", "slider_range", "tuner"]


def __getattr__(name):
    # TunerPage needs Panel: imported on first use, so that pmctl.app imports without it
    if name == "TunerPage":
        from .page import TunerPage  # noqa: PLC0415

        return TunerPage
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def tuner(settings=None, *, coeffs=None):
    """The tuner's page, to display inline in a notebook.

    Parameters
    ----------
    settings : TunerSettings, optional
        Initial settings; default :class:`TunerSettings`'s (PBCNDO on plant C2,
        10 N Coulomb friction, M = 3 kg).
    coeffs : str, optional
        A coefficient file (or a preset name) used for both the muscle and the
        controller's model, as ``pmctl app --coeffs``.

    Returns
    -------
    TunerPage
        The page: as the last expression of a cell it displays itself; its
        ``settings`` are what the controls show, ``last_good`` the run on display
        (a :class:`TunerRun`), and ``layout`` the Panel object
        (``page.layout.servable()`` serves it).

    Raises
    ------
    ImportError
        Without Panel (``pip install "pmctl[app]"``).

    Notes
    -----
    The first run starts when the page is displayed; each change of a control
    starts a new one in a background thread, so the notebook stays usable.
    """
    try:
        import panel as pn  # noqa: PLC0415 - the 'app' extra
    except ImportError as exc:
        raise ImportError('the tuner needs Panel: pip install "pmctl[app]"') from exc
    if pn.state.curdoc is None:     # a notebook: load Panel's JavaScript once
        pn.extension()
    return make_page(settings, coeffs=coeffs)


def make_page(settings=None, *, coeffs=None, attach=True):
    """A new :class:`TunerPage` (one per browser session); ``attach`` as TunerPage takes it."""
    from .page import TunerPage  # noqa: PLC0415 - needs Panel

    settings = TunerSettings() if settings is None else settings
    files = []
    if coeffs is not None:
        settings.plant = settings.model = str(coeffs)
        if coeffs not in TABLE1:
            files.append(str(coeffs))
    return TunerPage(settings, coefficient_files=files, attach=attach)
