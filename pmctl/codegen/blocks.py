"""Which Python blocks a controller is generated from, with their checked parameters."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CONTROLLER_LAWS", "controller_parts", "step_inputs"]

#: Block laws (``block.pmctl_block.options["law"]``) code can be generated for, with the
#: observer laws each may be combined with.
CONTROLLER_LAWS = {"pbc_controller": ("ndo",), "pid_controller": ()}

#: Signals the generated step reads (its inputs struct).
_MEASURED = ("x", "v", "x_ref", "v_ref", "a_ref")


@dataclass(frozen=True)
class Part:
    """One Python block of a generated controller, with its checked local parameters."""

    block: object
    info: object
    law: str
    local: dict

    @property
    def name(self):
        return self.block.name


def step_inputs(steps, u_all):
    """What the generated step reads at a sample, from the inputs of the loop's digital steps.

    Parameters
    ----------
    steps : list
        The controller's step, then the observer's if any
        (:class:`pmctl.sim.engine.CompiledLoop` steps).
    u_all : numpy.ndarray
        Every block's inputs after a sample pass.

    Returns
    -------
    dict
        ``x`` [m], ``v`` [m/s], ``x_ref`` [m], ``v_ref`` [m/s], ``a_ref``
        [m/s^2], as floats: the controller's reading where both blocks read a
        signal, 0 for one that no block reads.
    """
    signals = dict.fromkeys(_MEASURED, 0.0)
    for step in reversed(steps):               # the controller's reading wins
        u = u_all[step.inputs]
        signals.update((label, float(u[i])) for i, label in
                       enumerate(step.block.input_labels) if label in signals)
    return signals


def _law(block):
    info = getattr(block, "pmctl_block", None)
    return None if info is None else info.options.get("law")


def _describe(block):
    return f"block {getattr(block, 'name', block)!r}" + (
        f" ({_law(block)})" if _law(block) else "")


def controller_parts(controller, observer=None, params=None):
    """The controller block and its observer, checked, with their parameters.

    Parameters
    ----------
    controller : NonlinearIOSystem or InterconnectedSystem
        A controller block, or a loop holding one controller and at most one observer.
    observer : NonlinearIOSystem, optional
        The observer block (not with a loop).
    params : mapping, optional
        Overrides keyed ``"<block>.<name>"``.

    Returns
    -------
    list
        The controller's part, then the observer's if any, each a ``Part``.

    Raises
    ------
    ValueError
        For a block that is not a supported pmctl controller or observer, a
        loop whose observer does not read the controller's pressure, an unknown
        key or a parameter out of its range.
    """
    if hasattr(controller, "syslist"):
        if observer is not None:
            raise ValueError("pass either a loop or a controller block (and its observer), "
                             "not a loop and an observer")
        loop = controller
        roles = {}
        for block in loop.syslist:
            role = getattr(getattr(block, "pmctl_block", None), "role", None)
            roles.setdefault(role, []).append(block)
        controllers, observers = roles.get("controller", []), roles.get("observer", [])
        if len(controllers) != 1 or len(observers) > 1:
            raise ValueError(f"loop {loop.name!r} must hold one controller block and at most "
                             f"one observer block, has {len(controllers)} and {len(observers)}")
        controller, observer = controllers[0], (observers[0] if observers else None)
        base = dict(loop.params)
        problem = wiring_problem(loop, controller, observer)
        if problem:
            raise ValueError(problem)
    else:
        base = {**getattr(controller, "params", {}), **getattr(observer, "params", {})}
    law = _law(controller)
    if law not in CONTROLLER_LAWS:
        raise ValueError(f"controller must be a pmctl block of law "
                         f"{' or '.join(CONTROLLER_LAWS)}, got {_describe(controller)}")
    if observer is not None and _law(observer) not in CONTROLLER_LAWS[law]:
        allowed = CONTROLLER_LAWS[law]
        raise ValueError(f"observer of a {law} must be {' or '.join(allowed) or 'none'}, "
                         f"got {_describe(observer)}")
    blocks = [controller] + ([observer] if observer is not None else [])
    if len({b.name for b in blocks}) != len(blocks):
        raise ValueError(f"controller and observer need different names, both are "
                         f"{controller.name!r}")
    overrides = dict(params or {})
    unknown = [k for k in overrides if k not in base]
    if unknown:
        raise ValueError(f"unknown parameter {unknown[0]!r}; the blocks "
                         f"{', '.join(repr(b.name) for b in blocks)} have "
                         f"{', '.join(k for k in base)}")
    merged = {**base, **overrides}
    return [Part(b, b.pmctl_block, _law(b), b.pmctl_block.validate(merged)) for b in blocks]


def _sources(loop, block, signal):
    """``[(block name, output label, gain)]`` feeding input ``signal`` of ``block`` in ``loop``."""
    k = next(i for i, b in enumerate(loop.syslist) if b is block)
    row = loop.connect_map[loop.input_offset[k] + block.input_labels.index(signal)]
    found = []
    for j in np.flatnonzero(row):
        owner = max(i for i, off in enumerate(loop.output_offset)
                    if off <= j < off + loop.syslist[i].noutputs)
        source = loop.syslist[owner]
        found.append((source.name, source.output_labels[j - loop.output_offset[owner]],
                      float(row[j])))
    return found


def wiring_problem(loop, controller, observer):
    """Why ``loop`` wires its controller and observer differently from the generated code.

    The generated step feeds the observer the pressure it commands and the law the
    observer's estimate, and reads one measurement for both; a loop with a valve
    between controller and observer, say, cannot be reproduced by it.

    Returns
    -------
    str
        The problem, or ``""``.
    """
    if observer is None:
        if "d_hat" in controller.input_labels and _sources(loop, controller, "d_hat"):
            return (f"controller {controller.name!r} reads d_hat from a block of the loop, but "
                    "without an observer the generated code uses d_hat = 0")
        return ""
    if _sources(loop, observer, "P") != [(controller.name, "P", 1.0)]:
        return (f"observer {observer.name!r} must read the pressure P of controller "
                f"{controller.name!r} (no valve or other block in between): the generated "
                "code drives its observer with the pressure it commands")
    if _sources(loop, controller, "d_hat") != [(observer.name, "d_hat", 1.0)]:
        return (f"controller {controller.name!r} must read d_hat of observer "
                f"{observer.name!r}")
    for signal in _MEASURED:
        if (signal in controller.input_labels
                and _sources(loop, controller, signal) != _sources(loop, observer, signal)):
            return (f"controller {controller.name!r} and observer {observer.name!r} must read "
                    f"{signal} from the same block")
    return ""
