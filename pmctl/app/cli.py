"""``pmctl app``: serve the tuner on a local port and print its address."""

from __future__ import annotations

import errno

from .._cli import fail
from ..model.files import coefficients_argument

__all__ = ["register", "serve", "warm_up"]


def register(commands):
    """Add the ``app`` command to the ``pmctl`` sub-parsers ``commands``.

    Parameters
    ----------
    commands : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers`` returned.
    """
    app = commands.add_parser("app", help="serve the interactive tuner (needs pmctl[app])",
                              description="Serve the tuner on a local port and print its "
                              "address; open that address in a browser. Ctrl+C stops it.")
    app.add_argument("--port", type=int, default=5006, help="port to listen on (default 5006)")
    app.add_argument("--address", default="localhost",
                     help="address to listen on (default localhost: this machine only)")
    app.add_argument("--coeffs", default=None, metavar="C|C1|C2|FILE",
                     help="coefficient set of the muscle and the controller's model: a "
                     "Table 1 preset or a JSON file from 'pmctl identify' (default: "
                     "controller on C, muscle C2)")
    app.set_defaults(run=_run)


def serve(port=5006, *, address="localhost", coeffs=None):
    """Create the tuner's server (not yet running); one page per browser session.

    Parameters
    ----------
    port : int, default 5006
        Port to listen on, 1-65535.
    address : str, default "localhost"
        Address to listen on.
    coeffs : str, optional
        A coefficient file (or preset name) for the muscle and the controller's
        model, as :func:`pmctl.app.tuner` takes it.

    Returns
    -------
    bokeh.server.server.Server
        Listening already; ``server.start()`` and ``server.io_loop.start()`` run it.
        Each session's page shows its first run in the document it first sends; that
        run and the page's imports are done here once (:func:`warm_up`), and the next
        session's page is made ahead, once the browser has drawn the current one.

    Raises
    ------
    OSError
        When the port is in use, naming it and a way out.
    """
    try:
        import panel as pn  # noqa: PLC0415 - the 'app' extra
    except ImportError as exc:
        raise ImportError('pmctl app needs Panel: pip install "pmctl[app]"') from exc

    from . import make_page  # noqa: PLC0415

    if not (isinstance(port, int) and 1 <= port <= 65535):
        raise ValueError(f"port must be an integer from 1 to 65535, got {port!r}")
    origins = sorted({f"{host}:{port}" for host in ("localhost", "127.0.0.1", address)})
    spare = []          # a page made ahead, for the next session

    def session():
        page = spare.pop() if spare else make_page(coeffs=coeffs, attach=False)
        page.attach()
        pn.state.onload(refill)      # once the browser shows this page: the next one
        return page.layout

    def refill():
        if not spare:
            spare.append(make_page(coeffs=coeffs, attach=False))

    try:
        server = pn.serve({"/": session}, port=port,
                          address=address, websocket_origin=origins, show=False, start=False,
                          title="pmctl tuner", threaded=False, verbose=False)
    except OSError as exc:
        if exc.errno != errno.EADDRINUSE:
            raise
        raise OSError(exc.errno, f"port {port} on {address} is already in use (another "
                      f"pmctl app or server?): stop it, or choose a free port with --port, "
                      f"e.g. --port {port + 1 if port < 65535 else 5006}") from None
    warm_up(coeffs)
    refill()
    return server


def warm_up(coeffs=None):
    """Do a first page's work before any browser asks: imports, its figures, its first run.

    Parameters
    ----------
    coeffs : str, optional
        As for :func:`serve`; the run of its initial settings is kept for every session.
    """
    from . import make_page  # noqa: PLC0415
    from .runs import first_run  # noqa: PLC0415

    page = make_page(coeffs=coeffs)
    page.runner.close()
    first_run(page.read_settings())


def _run(args):
    try:
        coeffs = None if args.coeffs is None else args.coeffs
        if coeffs is not None:
            coefficients_argument(coeffs)        # a bad file fails here, in one line
        server = serve(args.port, address=args.address, coeffs=coeffs)
    except (ValueError, OSError, ImportError) as exc:
        return fail(exc)
    print(f"pmctl app: the tuner is at http://{args.address}:{args.port}/ "
          "(Ctrl+C stops it)", flush=True)
    server.start()
    try:
        server.io_loop.start()
    except KeyboardInterrupt:
        print("pmctl app: stopped", flush=True)
    return 0
